// Radial section (r, z) of the split-bottom Couette cell: [Ri, Ro] x [0, H], Ri = 0 (the axis) or an inner
// cylinder. The bottom is split at r = Rs: the disc (Ri < r < Rs) and the ring (r > Rs).
// Open it in Gmsh (parameters appear in the left panel) or let fem_couette set them
// through gmsh.parser.setNumber before merging. Lengths in metres.
DefineConstant[
  Ri = {0, Name "Parameters/Inner radius Ri (0: the axis)"},
  Rs = {0.09, Name "Parameters/Disc radius Rs"},
  Ro = {0.135, Name "Parameters/Outer radius Ro"},
  H = {0.06325, Name "Parameters/Fill height H"},
  h = {0.004, Name "Parameters/Mesh size, far field"},
  h_edge = {0.0005, Name "Parameters/Mesh size at the disc edge"},
  edge_zone = {0.01, Name "Parameters/Radius of the disc-edge zone"},
  h_band = {0.002, Name "Parameters/Mesh size along the band"},
  band_zone = {0.02, Name "Parameters/Half width of the band zone"},
  h_surface = {0.002, Name "Parameters/Mesh size under the free surface"},
  surface_zone = {0.005, Name "Parameters/Depth of the surface zone"}
];
// Band path from the disc edge (Rs, 0) upwards, as lists of r and z (at most 99 points): by default a guess.
If (!Exists(band_r))
  band_r[] = {Rs, 0.8 * Rs, 0.7 * Rs};
  band_z[] = {0, 0.5 * H, H};
EndIf

Point(1) = {Ri, 0, 0};
Point(2) = {Rs, 0, 0};
Point(3) = {Ro, 0, 0};
Point(4) = {Ro, H, 0};
Point(5) = {Ri, H, 0};
Line(1) = {1, 2};  // bottom disc
Line(2) = {2, 3};  // bottom ring
Line(3) = {3, 4};  // wall
Line(4) = {4, 5};  // free surface
Line(5) = {5, 1};  // the axis, or the inner cylinder
Curve Loop(1) = {1, 2, 3, 4, 5};
Plane Surface(1) = {1};

// The band guide is a curve outside the surface: it steers the size field only.
For i In {0 : #band_r[] - 1}
  Point(100 + i) = {band_r[i], band_z[i], 0};
EndFor
Spline(100) = {100 : 100 + #band_r[] - 1};
Transfinite Curve {100} = 2;  // a guide only: its own 1D mesh is never used
guides[] = {100};
// An optional second guide (a second band, e.g. the upper band of the two-band regime), at most 99 points.
If (Exists(band2_r))
  For i In {0 : #band2_r[] - 1}
    Point(200 + i) = {band2_r[i], band2_z[i], 0};
  EndFor
  Spline(101) = {200 : 200 + #band2_r[] - 1};
  Transfinite Curve {101} = 2;
  guides[] += {101};
EndIf

Field[1] = Distance; Field[1].PointsList = {2};
Field[2] = Threshold; Field[2].InField = 1;
Field[2].SizeMin = h_edge; Field[2].SizeMax = h; Field[2].DistMin = 0; Field[2].DistMax = edge_zone;
Field[3] = Distance; Field[3].CurvesList = {guides[]}; Field[3].Sampling = 200;
Field[4] = Threshold; Field[4].InField = 3;
Field[4].SizeMin = h_band; Field[4].SizeMax = h; Field[4].DistMin = band_zone; Field[4].DistMax = 2 * band_zone;
Field[5] = Distance; Field[5].CurvesList = {4}; Field[5].Sampling = 200;
Field[6] = Threshold; Field[6].InField = 5;
Field[6].SizeMin = h_surface; Field[6].SizeMax = h; Field[6].DistMin = surface_zone; Field[6].DistMax = 2 * surface_zone;
Field[7] = Min; Field[7].FieldsList = {2, 4, 6};
Background Field = 7;
Mesh.MeshSizeExtendFromBoundary = 0;
Mesh.MeshSizeFromPoints = 0;
Mesh.MeshSizeFromCurvature = 0;
Mesh.Algorithm = 6;

Physical Surface("granular_bed", 1) = {1};
Physical Curve("bottom_disc", 1) = {1};
Physical Curve("bottom_ring", 2) = {2};
Physical Curve("wall", 3) = {3};
Physical Curve("free_surface", 4) = {4};
If (Ri > 0)
  Physical Curve("inner_wall", 6) = {5};
Else
  Physical Curve("axis", 5) = {5};
EndIf
