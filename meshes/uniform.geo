// Radial section (r, z) as a structured grid: [Ri, Ro] x [0, H], n_r x n_z rectangles each cut into two
// triangles, the bottom split at r = Rs (a grid line: (Rs - Ri) / (Ro - Ri) n_r a whole number). The Gmsh
// twin of fem_couette's built-in uniform mesh (mesh.kind = "uniform", made by dolfinx.mesh.create_rectangle);
// the defaults are demos/scenes/annular_shear.toml's (mesh.cells = [200, 2]). Open it in Gmsh (parameters in
// the left panel), save a .msh, or give it as mesh.file. Lengths in metres.
DefineConstant[
  Ri = {0.06, Name "Parameters/Inner radius Ri (0: the axis)"},
  Rs = {0.07, Name "Parameters/Split radius Rs"},
  Ro = {0.08, Name "Parameters/Outer radius Ro"},
  H = {0.01, Name "Parameters/Fill height H"},
  n_r = {200, Name "Parameters/Cells across, n_r"},
  n_z = {2, Name "Parameters/Cells up, n_z"}
];
n_disc = Round((Rs - Ri) / (Ro - Ri) * n_r);

Point(1) = {Ri, 0, 0};
Point(2) = {Rs, 0, 0};
Point(3) = {Ro, 0, 0};
Point(4) = {Ro, H, 0};
Point(5) = {Rs, H, 0};
Point(6) = {Ri, H, 0};
Line(1) = {1, 2};  // bottom disc
Line(2) = {2, 3};  // bottom ring
Line(3) = {3, 4};  // wall
Line(4) = {4, 5};  // free surface, outer part
Line(5) = {5, 6};  // free surface, inner part
Line(6) = {6, 1};  // the axis, or the inner cylinder
Line(7) = {2, 5};  // inside: the grid line r = Rs
Curve Loop(1) = {1, 7, 5, 6};
Plane Surface(1) = {1};
Curve Loop(2) = {2, 3, 4, -7};
Plane Surface(2) = {2};
Transfinite Curve {1, 5} = n_disc + 1;
Transfinite Curve {2, 4} = n_r - n_disc + 1;
Transfinite Curve {3, 6, 7} = n_z + 1;
Transfinite Surface {1} = {1, 2, 5, 6} Right;
Transfinite Surface {2} = {2, 3, 4, 5} Right;

Physical Curve("bottom_disc", 1) = {1};
Physical Curve("bottom_ring", 2) = {2};
Physical Curve("wall", 3) = {3};
Physical Curve("free_surface", 4) = {4, 5};
If (Ri > 0)
  Physical Curve("inner_wall", 6) = {6};
Else
  Physical Curve("axis", 5) = {6};
EndIf
Physical Surface("granular_bed", 1) = {1, 2};
