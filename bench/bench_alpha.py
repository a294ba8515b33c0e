"""Time alpha testing: the camera pass and each shadow technique with cut-out cards, and without.

Run from the repository root: ``python bench/bench_alpha.py [--repeats N] [--no-record]``.
The scene: a ground of 2 x 160 x 160 triangles and 24 cards (two triangles each) with a
256 x 256 checker alpha texture (trilinear), a sun, 960 x 540.  Each figure is the median
wall time of ``--repeats`` fresh renderers (CPU time beside it), for the cards alpha-tested
and for the same cards opaque: the cost of the alpha test is the difference.  Records the
figures in docs/benchmarks.md (section "alpha").
"""

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from report import median_timed, record  # noqa: E402

import core  # noqa: E402
from core.texture import Texture  # noqa: E402

TECHNIQUES = ("none", "raytraced", "shadow_map", "psm")


def scene(alpha, n=160, cards=24, width=960, height=540):
    xs = np.linspace(-5, 5, n + 1)
    gx, gy = np.meshgrid(xs, xs)
    v = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + 1, i.ravel() + n + 2, i.ravel() + n + 1
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    ground = core.Mesh(v, tris, uv=(v[:, :2] + 5) / 10, name="ground")
    cells = (np.indices((256, 256)) // 16).sum(0) % 2
    tex = Texture(np.concatenate([np.full((256, 256, 3), 0.7), cells[..., None].astype(float)], axis=2),
                  colorspace="linear", filter="trilinear")
    meshes = [ground]
    rng = np.random.default_rng(0)
    q = np.array([[-0.5, 0, 0], [0.5, 0, 0], [0.5, 0, 1], [-0.5, 0, 1.0]])
    for k in range(cards):
        at = rng.uniform(-3, 3, 2)
        meshes.append(core.Mesh(q + [at[0], at[1], 0.2], [[0, 1, 2], [0, 2, 3]], uv=q[:, [0, 2]] + [0.5, 0],
                                material_ids=1, name=f"card{k}"))
    mats = [core.Material(name="ground"), core.Material(name="card", alpha_texture=tex if alpha else None)]
    cam = core.Camera.look_at((0, -8, 4), (0, 0, 0.3), up=(0, 0, 1), fov_deg=50, width=width, height=height)
    return core.Scene(meshes, mats, [core.DirectionalLight((0.4, 0.6, -1.0))], cam)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-record", action="store_true")
    args = parser.parse_args()
    rows = []
    for technique in TECHNIQUES:
        figures = {}
        for alpha in (False, True):
            s = scene(alpha)

            def run(s=s, technique=technique):
                r = core.Renderer(s, shadow_options={"shadow_map_resolution": 2048, "psm_resolution": 2048})
                r.render(lighting="phong", shading="phong", shadows=technique)
            figures[alpha] = median_timed(run, args.repeats, warm_up=False)
        (w0, c0), (w1, c1) = figures[False], figures[True]
        label = "camera pass + shading" if technique == "none" else technique
        print(f"{label}: opaque {w0:.3f} s (cpu {c0:.3f}), alpha-tested {w1:.3f} s (cpu {c1:.3f}), "
              f"x{w1 / w0:.2f}")
        rows.append((f"{label}, cards opaque / alpha-tested", f"{w0:.3f} s / {w1:.3f} s (x{w1 / w0:.2f})", None))
    if not args.no_record:
        record("alpha", rows, note=f"Medians of {args.repeats} fresh renderers, 960 x 540, 51k triangles, "
               "24 cut-out cards with a 256^2 trilinear alpha texture, one sun.", title="Alpha testing")


if __name__ == "__main__":
    main()
