#!/usr/bin/env python3
"""torus_obj.py - writes scenes/meshes/torus.obj, the small mesh the README's
`tm3 render FILE.obj` example renders: a torus about the z axis (ring radius 1,
tube radius 0.35, 32 x 16 quads split into 1,024 triangles, shared vertices).
Usage: python3 tools/torus_obj.py > scenes/meshes/torus.obj"""
import math

RING, TUBE, NU, NV = 1.0, 0.35, 32, 16
print("# torus: ring radius %g, tube radius %g, %d x %d quads = %d triangles" % (RING, TUBE, NU, NV, 2 * NU * NV))
print("# written by tools/torus_obj.py (tm3rt); render: tm3 render scenes/meshes/torus.obj")
for i in range(NU):
    u = 2 * math.pi * i / NU
    for j in range(NV):
        v = 2 * math.pi * j / NV
        r = RING + TUBE * math.cos(v)
        print("v %.6f %.6f %.6f" % (r * math.cos(u), r * math.sin(u), TUBE * math.sin(v)))
for i in range(NU):
    for j in range(NV):
        a = i * NV + j + 1
        b = ((i + 1) % NU) * NV + j + 1
        c = ((i + 1) % NU) * NV + (j + 1) % NV + 1
        d = i * NV + (j + 1) % NV + 1
        print("f %d %d %d" % (a, b, c))
        print("f %d %d %d" % (a, c, d))
