#!/usr/bin/env python3
"""Light leaks where surfaces meet: the indirect light of a render against a reference
in the bands where the floor meets upright faces (block sides, walls), beside the same
surfaces as a whole.

    contact_leaks.py TEST.exr REFERENCE.exr [--band PIXELS]

A band is the floor pixels within --band pixels (default 4) of an upright face's pixel at
nearly the same depth (a contact, not an occluding silhouette), and the upright faces'
pixels near the floor alike. A leak shows as a band brighter than its surface overall
(its ratio above the surface's). Needs numpy and mitsuba (for reading EXR layers), as in
the .venv-mitsuba that .ci/run makes.
"""

import argparse

import numpy as np
import mitsuba as mi

mi.set_variant("scalar_rgb")


def layers(path):
    bitmap = mi.Bitmap(path)
    names = [f.name for f in bitmap.struct_()]
    data = np.array(bitmap, copy=False)
    return {n: data[..., i] for i, n in enumerate(names)}


def luminance(image, layer):
    return 0.2126 * image[layer + ".R"] + 0.7152 * image[layer + ".G"] + 0.0722 * image[layer + ".B"]


def near(mask, other, depth, band, max_dz):
    """Pixels of `mask` within `band` pixels of an `other` pixel at about their depth."""
    h, w = mask.shape
    out = np.zeros_like(mask)
    for dy in range(-band, band + 1):
        for dx in range(-band, band + 1):
            src_y, dst_y = slice(max(0, dy), h + min(0, dy)), slice(max(0, -dy), h + min(0, -dy))
            src_x, dst_x = slice(max(0, dx), w + min(0, dx)), slice(max(0, -dx), w + min(0, -dx))
            hit = np.zeros_like(mask)
            hit[dst_y, dst_x] = other[src_y, src_x] & (np.abs(depth[src_y, src_x] - depth[dst_y, dst_x]) < max_dz)
            out |= mask & hit
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("test")
    parser.add_argument("reference")
    parser.add_argument("--band", type=int, default=4)
    args = parser.parse_args()
    test, ref = layers(args.test), layers(args.reference)
    nx, ny, nz, depth = test["normal.X"], test["normal.Y"], test["normal.Z"], test["depth.Z"]
    floor = ny > 0.99
    upright = (np.abs(ny) < 0.01) & (np.abs(nx) + np.abs(nz) > 0.99)
    max_dz = 0.015 * float(np.median(depth[np.isfinite(depth)]))
    lit_t, lit_r = luminance(test, "indirect"), luminance(ref, "indirect")
    for name, mask in [
        ("floor, all", floor),
        ("floor at contacts", near(floor, upright, depth, args.band, max_dz)),
        ("upright faces, all", upright),
        ("upright at contacts", near(upright, floor, depth, args.band, max_dz)),
    ]:
        ratio = lit_t[mask].sum() / max(lit_r[mask].sum(), 1e-12)
        print(f"{name:20s} indirect ratio test/reference {ratio:.4f} over {int(mask.sum())} pixels")


if __name__ == "__main__":
    main()
