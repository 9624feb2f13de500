"""The physics: the scene, the mu(I) rheology, the weak form as named terms, published laws."""
