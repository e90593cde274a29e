#!/usr/bin/env python3
"""Render a Mitsuba 3 scene (as written by `pbgi-export --mitsuba`) to a linear RGB EXR.

    mitsuba_render.py SCENE.xml OUT.exr [--spp N] [--seed S] [--variant V]

--variant auto (the default) takes llvm_ad_rgb when it works (it needs libLLVM >= 16)
and falls back to scalar_rgb. Prints one JSON line: variant, spp, seed, seconds, size.
Exit status 2 when Mitsuba cannot be imported (the caller may skip), 1 on other errors.
"""

import argparse
import json
import os
import subprocess
import sys
import time


def jit_works(variant):
    """Whether a JIT variant renders here. Probed in a child process: without libLLVM >= 16
    drjit aborts the whole process (an LLVM "Cannot select" error), which no except catches."""
    probe = (
        "import mitsuba as mi; mi.set_variant(%r); "
        "mi.render(mi.load_dict({'type': 'scene', 's': {'type': 'sphere'}, 'i': {'type': 'path'}, "
        "'c': {'type': 'perspective', 'film': {'type': 'hdrfilm', 'width': 4, 'height': 4}}}), spp=1)"
    ) % variant
    try:
        r = subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"probe failed: {e}"
    if r.returncode == 0:
        return None
    lines = r.stderr.decode(errors="replace").strip().splitlines()
    return lines[-1] if lines else f"probe exited with status {r.returncode}"


def pick_variant(mi, wanted, probe=True):
    candidates = ["llvm_ad_rgb", "scalar_rgb"] if wanted == "auto" else [wanted]
    errors = []
    for v in candidates:
        if v not in mi.variants():
            errors.append(f"{v}: not in this build")
            continue
        if probe and v.startswith(("llvm_", "cuda_")):
            why = jit_works(v)
            if why is not None:
                errors.append(f"{v}: {why}")
                continue
        try:
            mi.set_variant(v)
            return v
        except Exception as e:  # noqa: BLE001 - any failure means: try the next one
            errors.append(f"{v}: {e}")
    raise RuntimeError("no usable Mitsuba variant: " + "; ".join(errors))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("out")
    ap.add_argument("--spp", type=int, default=None, help="samples per pixel [default: the XML's]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default="auto", help="auto, llvm_ad_rgb, scalar_rgb, ...")
    ap.add_argument(
        "--no-probe",
        action="store_true",
        help="trust a JIT variant without the probe render in a child (a timed caller that has "
        "already rendered with it; an unusable one then aborts this process)",
    )
    args = ap.parse_args()

    try:
        import mitsuba as mi
    except ImportError as e:
        print(f"mitsuba_render: cannot import mitsuba: {e}", file=sys.stderr)
        return 2
    try:
        variant = pick_variant(mi, args.variant, probe=not args.no_probe)
        started = time.time()
        scene = mi.load_file(args.scene)
        image = mi.render(scene, spp=args.spp or 0, seed=args.seed)
        bitmap = mi.Bitmap(image, pixel_format=mi.Bitmap.PixelFormat.RGB)
        tmp = args.out + ".tmp.exr"
        bitmap.write(tmp)
        os.replace(tmp, args.out)
        seconds = time.time() - started
    except Exception as e:  # noqa: BLE001 - one clear line for the caller
        print(f"mitsuba_render: error: {args.scene}: {e}", file=sys.stderr)
        return 1
    size = scene.sensors()[0].film().size()
    spp = args.spp or scene.sensors()[0].sampler().sample_count()
    print(
        json.dumps(
            {"variant": variant, "spp": spp, "seed": args.seed, "seconds": seconds, "size": [int(size[0]), int(size[1])]}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
