#!/usr/bin/env python3
"""Writes cornell-box.obj from the numbers of Mitsuba 3's built-in `mi.cornell_box()`.

Every shape is Mitsuba's unit rectangle ([-1,1]^2 at z = 0, normal +z) or unit cube
([-1,1]^3) placed by the same `to_world` transform as in the built-in scene dictionary
(translate . rotate . scale). Faces are quads, counter-clockwise seen from their front,
with their face normal as `vn`. Run: python3 generate.py > cornell-box.obj
"""
import math


def rot_x(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[1, 0, 0], [0, c, -s], [0, s, c]]


def rot_y(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[c, 0, s], [0, 1, 0], [-s, 0, c]]


IDENTITY = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]


def apply(m, v):
    return [sum(m[i][k] * v[k] for k in range(3)) for i in range(3)]


def transform(translate, rotate, scale):
    def f(p):
        q = [p[i] * scale[i] for i in range(3)]
        q = apply(rotate, q)
        return [q[i] + translate[i] for i in range(3)]
    return f


RECT = [[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]]
# Cube faces, counter-clockwise seen from outside.
CUBE = [
    [[-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],      # +z
    [[1, -1, -1], [-1, -1, -1], [-1, 1, -1], [1, 1, -1]],  # -z
    [[1, -1, 1], [1, -1, -1], [1, 1, -1], [1, 1, 1]],      # +x
    [[-1, -1, -1], [-1, -1, 1], [-1, 1, 1], [-1, 1, -1]],  # -x
    [[-1, 1, 1], [1, 1, 1], [1, 1, -1], [-1, 1, -1]],      # +y
    [[-1, -1, -1], [1, -1, -1], [1, -1, 1], [-1, -1, 1]],  # -y
]

SHAPES = [
    ("floor", "white", RECT, transform([0, -1, 0], rot_x(-90), [1, 1, 1])),
    ("ceiling", "white", RECT, transform([0, 1, 0], rot_x(90), [1, 1, 1])),
    ("back", "white", RECT, transform([0, 0, -1], IDENTITY, [1, 1, 1])),
    ("green-wall", "green", RECT, transform([1, 0, 0], rot_y(-90), [1, 1, 1])),
    ("red-wall", "red", RECT, transform([-1, 0, 0], rot_y(90), [1, 1, 1])),
    ("light", "light", RECT, transform([0, 0.99, 0.01], rot_x(90), [0.23, 0.19, 0.19])),
    ("small-box", "white", CUBE, transform([0.335, -0.7, 0.38], rot_y(-17), [0.3, 0.3, 0.3])),
    ("large-box", "white", CUBE, transform([-0.33, -0.4, -0.28], rot_y(18.25), [0.3, 0.61, 0.3])),
]


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def fmt(x):
    x = 0.0 if abs(x) < 5e-10 else x
    return f"{x:.9g}"


def main():
    print("# Cornell box of Mitsuba 3's mi.cornell_box(), written by generate.py from its numbers.")
    print("# Right-handed, +y up; the camera looks down -z from z = 3.9. Faces are CCW seen from the front.")
    print("mtllib cornell-box.mtl")
    nv = nn = 0
    for name, material, faces, f in SHAPES:
        print(f"o {name}")
        print(f"usemtl {material}")
        for face in faces:
            pts = [f(p) for p in face]
            n = cross(sub(pts[1], pts[0]), sub(pts[2], pts[0]))
            length = math.sqrt(sum(c * c for c in n))
            for p in pts:
                print("v " + " ".join(fmt(c) for c in p))
            print("vn " + " ".join(fmt(c / length) for c in n))
            nn += 1
            print("f " + " ".join(f"{nv + i + 1}//{nn}" for i in range(4)))
            nv += 4


if __name__ == "__main__":
    main()
