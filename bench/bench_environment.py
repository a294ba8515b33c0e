"""Environment mapping: the lobes' energy, the pre-filtering time, the frame's overhead (not a timed test).

Prints and records in docs/benchmarks.md:

* the directional albedo A(n.v) of each specular term, (1 / pi) int t dl of
  unit alpha_sp (what a uniform white environment reflects), for a range of
  s and m, and the same with the Blender exporter's alpha_sp = F0 (s + 8) / 8
  (docs/export.md: Phong's and Blinn-Phong's for lamps) for a metal of F0 = 1; the plot
  docs/images/lobe_energy.png;
* pre-filtering a 1024 x 512 HDR (a sky gradient and a sun disc, made here)
  for one material of each model: cold (the map's average onto the working
  grid and the two levels of its parameter), and cached (0 s: nothing is
  computed again); and every level of each model's ladder;
* the 960 x 540 frame of bench_render.py with the HDR as the world (ambient
  from the environment, environment mapping on every material) against the
  same frame without an environment (targets: <= 15 % more, <= 1 s, 0 s), and
  the thread CPU of the environment's own calls inside the frame (the
  background, the SH ambient, the environment's light in shading), which the
  rest of the frame's noise does not blur, and the GIL waits in them (their
  threads' voluntary context switches: with two render threads in short NumPy
  calls, each wait is a hand-over of the GIL, and each costs CPU);
* ``--only steps``: the environment's steps one by one on that frame's own
  points (its 351k shading samples and 167k background rays, recorded from
  one render), thread CPU nanoseconds per point, and NumPy's own cost of the
  operations they are made of (what the floor is made of; not recorded).

Wall-clock and CPU seconds (time.process_time, all threads) both, the
target beside each figure: on a loaded machine the CPU time is the steadier
figure.  The frame's renders use the renderer's default thread count (all
cores), as bench_render.py's do.

``--against OLD_TREE`` renders that frame with another checkout's core and this one's, alternating in
one process (the steadier comparison on a loaded machine), and says whether the images are equal.

    .venv/bin/python bench/bench_environment.py [--no-record] [--no-plot] [--only prefilter|frame|steps] [--threads N]
    .venv/bin/python bench/bench_environment.py --against OLD_TREE [--repeat 9] [--threads N]
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
from bench_render import scene  # noqa: E402
from report import record, run_timed  # noqa: E402

import core  # noqa: E402
from core import environment as lat_long  # noqa: E402
from core import envmap, lighting  # noqa: E402
from core import text as font  # noqa: E402

SHININESS = (1, 4, 16, 64, 256, 1024)
ROUGHNESS = (0.8, 0.4, 0.2, 0.1, 0.05)
VIEWS = (1.0, 0.5, 0.2)


def hdr_sky(height=512, width=1024, sun=(0.4, -0.3, 0.55), sun_deg=2.0, sun_radiance=2000.0):
    """A latitude-longitude HDR: a blue sky gradient above a grey ground and a sun disc (radiance units)."""
    d = lat_long.texel_directions(height, width)
    z = d[2]
    sky = np.where(z[..., None] > 0,
                   np.array([0.35, 0.55, 1.0]) * (0.4 + 0.6 * (1 - np.clip(z, 0, 1)))[..., None] + 0.1,
                   np.array([0.18, 0.16, 0.14]) * np.ones_like(z)[..., None])
    s = np.asarray(sun, dtype=np.float64)
    s /= np.linalg.norm(s)
    disc = np.tensordot(s, d, axes=1) > np.cos(np.radians(sun_deg / 2))
    sky[disc] = sun_radiance * np.array([1.0, 0.95, 0.85])
    return sky


def energies():
    rows = []
    print("directional albedo A(n.v) = (1/pi) int t dl, unit alpha_sp; n.v =", ", ".join(map(str, VIEWS)))
    for model in ("phong", "blinn_phong"):
        for s in SHININESS:
            a = envmap.directional_albedo(model, s, VIEWS)
            principled = a * (s + 8) / 8
            print(f"  {model:12s} s = {s:5d}: A = {', '.join(f'{x:.4f}' for x in a)};"
                  f"  x (s + 8) / 8 = {', '.join(f'{x:.3f}' for x in principled)}")
            rows.append((f"{model} s = {s}: A, n.v = 1 / 0.5 / 0.2",
                         " / ".join(f"{x:.4f}" for x in a), None))
    for m in ROUGHNESS:
        a = envmap.directional_albedo("cook_torrance", m, VIEWS, f0=(1.0, 1.0, 1.0))[0]
        a4 = envmap.directional_albedo("cook_torrance", m, VIEWS, f0=(0.04, 0.04, 0.04))[0]
        print(f"  cook_torrance m = {m:4.2f}: A(F0=1) = {', '.join(f'{x:.4f}' for x in a)};"
              f"  A(F0=0.04) = {', '.join(f'{x:.4f}' for x in a4)}")
        rows.append((f"cook_torrance m = {m}: A (F0 = 1), n.v = 1 / 0.5 / 0.2", " / ".join(f"{x:.4f}" for x in a),
                     None))
    return rows


def plot(path):
    """Three panels of A against the view angle, one curve per s or m: log10 A for Phong and Blinn-Phong,
    linear A for Cook-Torrance (F0 = 1: its D carries no 1/pi, so A is 4 / pi times the microfacet albedo)."""
    w, h, pad, legend = 300, 220, 48, 44
    image = np.full((h + 2 * pad + legend, 3 * (w + pad) + pad, 3), 0.92)
    theta = np.linspace(0.0, np.radians(89.0), 400)
    mu = np.cos(theta)
    colours = [(0.8, 0.1, 0.1), (0.9, 0.45, 0.0), (0.6, 0.6, 0.0), (0.1, 0.6, 0.1), (0.1, 0.3, 0.9),
               (0.5, 0.1, 0.7)]
    panels = [("PHONG: LOG A", "phong", SHININESS, "s", True), ("BLINN-PHONG: LOG A", "blinn_phong", SHININESS, "s",
                                                                True),
              ("COOK-TORRANCE F0=1: A", "cook_torrance", ROUGHNESS, "m", False)]
    for k, (title, model, values, name, log) in enumerate(panels):
        x0, y0 = pad + k * (w + pad), pad
        lo, hi = (-3.5, 0.5) if log else (0.0, 1.5)
        image[y0:y0 + h, x0:x0 + w] = 1.0
        ticks = range(int(np.ceil(lo)), int(np.floor(hi)) + 1) if log else (0.0, 0.5, 1.0, 1.5)
        for tick in ticks:
            y = y0 + int(round((hi - tick) / (hi - lo) * (h - 1)))
            image[y, x0:x0 + w] = 0.8
            label = (f"1E{tick}" if tick else "1") if log else f"{tick:.1f}"
            font.draw_text(image, label, x0 - 8 * len(label) - 4, y - 4, color=(0.2, 0.2, 0.2))
        for j, value in enumerate(values):
            f0 = (1.0, 1.0, 1.0) if model == "cook_torrance" else None
            a = envmap.directional_albedo(model, value, mu, f0=f0)
            a = a[0] if a.ndim == 2 else a
            shown = np.log10(np.maximum(a, 10 ** lo)) if log else a
            ya = np.clip((hi - shown) / (hi - lo) * (h - 1), 0, h - 1)
            xa = theta / theta[-1] * (w - 1)
            fine = np.linspace(0, len(xa) - 1, 3000)
            xs = np.interp(fine, np.arange(len(xa)), xa)
            ys = np.interp(fine, np.arange(len(xa)), ya)
            for dx in (0, 1):                                       # a two-pixel line, densely sampled
                for dy in (0, 1):
                    image[np.clip(ys.astype(int) + dy, 0, h - 1) + y0, np.clip(xs.astype(int) + dx, 0, w - 1) + x0] = \
                        colours[j]
            label = f"{name}={value:g}"
            font.draw_text(image, label, x0 + (j % 3) * 100, y0 + h + 24 + 12 * (j // 3), color=colours[j])
        font.draw_text(image, title, x0, 12, color=(0.1, 0.1, 0.1))
        font.draw_text(image, "VIEW ANGLE 0 .. 89 DEG", x0 + 60, y0 + h + 6, color=(0.2, 0.2, 0.2))
    core.image.write_image(path, image)
    print(f"wrote {path}")


def picture(path, sky):
    """Three balls in the HDR sky (a polished and a rough gold, a glossy red plastic), the three lighting
    models x the three shading modes, no lamps: each model's lobe filtering the sky, the Principled weights
    of docs/export.md (Cook-Torrance pi / 4, Fresnel on environment light for Phong and Blinn-Phong)."""
    from core import primitives
    from core.principled import Principled
    v, t = primitives.uv_sphere(0.9, 48, 24)
    balls = [core.Mesh(v, t, transform=primitives.translate_scale((x, 0.0, 0.9)), material_ids=i, name=f"b{i}")
             for i, x in enumerate((-2.0, 0.0, 2.0))]
    gv, gt = primitives.plane(12, 4)
    ground = core.Mesh(gv, gt, material_ids=3, name="ground")
    mats = [core.Material.from_principled("gold", Principled((1.0, 0.78, 0.34), 1.0, 0.15, (0.04,) * 3)),
            core.Material.from_principled("rough gold", Principled((1.0, 0.78, 0.34), 1.0, 0.45, (0.04,) * 3)),
            core.Material.from_principled("red plastic", Principled((0.6, 0.05, 0.04), 0.0, 0.25, (0.04,) * 3)),
            core.Material.from_principled("ground", Principled((0.3, 0.3, 0.3), 0.0, 0.8, (0.04,) * 3))]
    cam = core.Camera.look_at((0.0, -7.0, 2.2), (0.0, 0.0, 0.8), fov_deg=40, width=280, height=120, near=0.1,
                              far=100)
    scene = core.Scene(balls + [ground], mats, [], cam, environment=core.Environment(image=sky, strength=0.6),
                       ambient_source="environment")
    grid = core.compare(scene, title="ENVIRONMENT MAPPING: HDR SKY, NO LAMPS")
    core.image.write_image(path, np.clip(grid.image, 0.0, 1.0))
    print(f"wrote {path}")


def prefiltering(sky):
    rows = []
    cases = [("phong", core.Material(shininess=30.0)), ("blinn_phong", core.Material(shininess=30.0)),
             ("cook_torrance", core.Material(roughness=0.25))]
    direction = np.array([[0.0], [0.0], [1.0]])
    for model, mat in cases:
        envmap.clear_cache()
        env = core.Environment(image=sky)
        params = lighting.SurfaceParams.from_material(mat, 1)
        level = envmap.level_of(model, params)

        def lookup(env=env, model=model, level=level):
            return envmap.prefiltered_radiance(env, model, level, direction)
        _, wall, cpu = run_timed(lookup)
        info = envmap.cache_info()
        _, wall2, cpu2 = run_timed(lookup)
        again = envmap.cache_info()["misses"] - info["misses"]
        what = f"s = {mat.shininess:g}" if model != "cook_torrance" else f"m = {mat.roughness:g}"
        print(f"pre-filter 1024x512 for {model} ({what}, levels {int(level[0])}, {int(level[0]) + 1}): "
              f"{wall:.3f} s wall, {cpu:.3f} s CPU, {info['misses']} maps computed (target 1 s: "
              f"{'met' if max(wall, cpu) <= 1.0 else 'MISSED'}); cached: {wall2 * 1e3:.2f} ms wall, "
              f"{cpu2 * 1e3:.2f} ms CPU, {again} computed (target 0 s: {'met' if again == 0 else 'MISSED'})")
        rows.append((f"pre-filter a 1024x512 HDR for one {model} material (cold)", f"{wall:.3f} s ({cpu:.3f} s CPU)",
                     "1 s"))
        rows.append(("the same, cached", f"{wall2 * 1e3:.2f} ms ({cpu2 * 1e3:.2f} ms CPU), {again} maps computed",
                     "0 s"))
    for model in ("phong", "blinn_phong", "cook_torrance"):
        envmap.clear_cache()
        env = core.Environment(image=sky)
        top = envmap._MAX_LEVEL[model]

        def ladder(env=env, model=model, top=top):
            for lv in range(top + 1):
                envmap._pair_map(env, model, "beckmann", lv)
        _, wall, cpu = run_timed(ladder)
        info = envmap.cache_info()
        print(f"every level of {model} ({top + 1} levels, {info['misses']} maps computed, {info['entries']} cache "
              f"entries, {info['bytes'] / 2**20:.1f} MiB held): {wall:.2f} s wall, {cpu:.2f} s CPU")
        rows.append((f"every level of the {model} ladder ({top + 1})", f"{wall:.2f} s ({cpu:.2f} s CPU)", None))
    envmap.clear_cache()
    return rows


def frame(sky, threads=None):
    plain = scene(200_000, 960, 540)
    env = core.Environment(image=sky)
    lit = core.Scene(plain.meshes, plain.materials, plain.lights, plain.camera, ambient=plain.ambient,
                     environment=env, ambient_source="environment")
    none = [core.Material(m.name, ambient=m.ambient, diffuse=m.diffuse, specular=m.specular, shininess=m.shininess,
                          roughness=m.roughness, f0=m.f0, reflection="none") for m in plain.materials]
    ambient_only = core.Scene(plain.meshes, none, plain.lights, plain.camera, ambient=plain.ambient,
                              environment=env, ambient_source="environment")
    rows = []
    cases = (("no environment", plain), ("HDR world, SH ambient only", ambient_only),
             ("HDR world, SH ambient + environment mapping", lit))
    for _, s in cases:
        core.render(s, lighting="blinn_phong", shading="phong", threads=threads)   # warm up: levels pre-filtered
    walls = {label: [] for label, _ in cases}
    cpus = {label: [] for label, _ in cases}
    own = {label: [] for label, _ in cases}
    spent, waits = [], []
    switches = {label: [] for label, _ in cases}
    with _timing_the_environment(spent, waits):
        for _ in range(5):                 # interleaved, so that a change of the machine's load hits all three
            for label, s in cases:
                spent.clear()
                waits.clear()
                _, wall, cpu = run_timed(lambda s=s: core.render(s, lighting="blinn_phong", shading="phong",
                                                                 threads=threads))
                walls[label].append(wall)
                cpus[label].append(cpu)
                own[label].append(sum(spent))
                switches[label].append(sum(waits))
    base = None
    for label, _ in cases:
        t, c = statistics.median(walls[label]), statistics.median(cpus[label])
        base = (t, c) if base is None else base
        added = "" if base == (t, c) else \
            f"; target +15 %: {'met' if max(t / base[0], c / base[1]) <= 1.15 else 'MISSED'}"
        print(f"960x540 frame, {label}: {t:.3f} s wall, {c:.3f} s CPU (medians of 5, interleaved): "
              f"{100 * (t / base[0] - 1):+.1f} % wall, {100 * (c / base[1] - 1):+.1f} % CPU{added}")
        if base != (t, c):
            e = statistics.median(own[label])
            print(f"  of which the environment's own calls (background rays and lookup, SH ambient, environment "
                  f"light): {e * 1e3:.1f} ms CPU, {100 * e / base[1]:.1f} % of the frame without an environment; "
                  f"{statistics.median(switches[label]):.0f} GIL waits in them (voluntary context switches)")
        rows.append((f"960x540 frame of bench_render, {label}",
                     f"{t:.3f} s ({100 * (t / base[0] - 1):+.1f} %; {c:.3f} s CPU, {100 * (c / base[1] - 1):+.1f} %)",
                     "+15 %" if base != (t, c) else None))
    return rows


class _timing_the_environment:
    """Within the block, every call of the renderer's environment steps (the background's camera
    rays and lookup, the SH ambient, the environment's light in shading, each on the thread that
    runs it) adds its thread CPU seconds to ``spent`` (a list: appends are safe from the renderer's
    threads).  The background's copy into the image is left out."""

    def __init__(self, spent, waits, package=core):
        self.spent, self.waits = spent, waits
        name = package.__name__
        self.owners = [(sys.modules[f"{name}.shading"], "environment_light"),
                       (sys.modules[f"{name}.shading"], "environment_ambient"),
                       (sys.modules[f"{name}.envmap"], "background"),
                       (sys.modules[f"{name}.render"], "camera_ray_directions")]

    def __enter__(self):
        self.real = [getattr(owner, name) for owner, name in self.owners]
        for (owner, name), fn in zip(self.owners, self.real):
            def timed(*args, _fn=fn, **kwargs):
                start, waits = time.thread_time(), _voluntary_switches()
                try:
                    return _fn(*args, **kwargs)
                finally:
                    self.spent.append(time.thread_time() - start)
                    self.waits.append(_voluntary_switches() - waits)
            setattr(owner, name, timed)
        return self

    def __exit__(self, *exc):
        for (owner, name), fn in zip(self.owners, self.real):
            setattr(owner, name, fn)


try:
    import resource
except ImportError:                        # not on Windows: no per-thread switch counts there
    resource = None


def frame_against(sky, tree, threads, repeat):
    """The SH + environment-mapping frame of ``tree``'s core (A) and of this checkout's (B), alternating in one
    process (--against): wall and CPU, the environment's own calls (each core's own functions) and the GIL
    waits in them, and whether the two images are equal to the bit."""
    import tempfile

    from bench_revisions import load_core
    cores = {"A": load_core(tree, "core_a"), "B": core}
    plain = scene(200_000, 960, 540)
    lit = core.Scene(plain.meshes, plain.materials, plain.lights, plain.camera, ambient=plain.ambient,
                     environment=core.Environment(image=sky), ambient_source="environment")
    with tempfile.TemporaryDirectory() as folder:           # both through the scene file: A's classes, the same arrays
        path = os.path.join(folder, "frame.npz")
        core.save_scene(lit, path)
        scenes = {label: c.load_scene(path) for label, c in cores.items()}
    spent, waits = [], []
    timers = {label: _timing_the_environment(spent, waits, c) for label, c in cores.items()}
    images, times = {}, {label: [] for label in cores}
    for round_ in range(repeat + 1):                      # the first round warms up (levels pre-filtered)
        for label in ("A", "B") if round_ % 2 else ("B", "A"):    # ABBA: neither is always second
            c = cores[label]
            spent.clear()
            waits.clear()
            with timers[label]:
                result, wall, cpu = run_timed(lambda c=c, label=label: c.render(
                    scenes[label], lighting="blinn_phong", shading="phong", threads=threads))
            images[label] = np.concatenate([result.color, result.alpha[..., None]], axis=-1)
            if round_:
                times[label].append((wall, cpu, sum(spent), sum(waits)))
    print(f"960x540 frame, HDR world, SH ambient + environment mapping; {repeat} rounds alternating, "
          f"A = {os.path.abspath(tree)}, B = this checkout, load average {os.getloadavg()[0]:.1f}")
    med = {}
    for label, t in times.items():
        med[label] = [statistics.median(x[i] for x in t) for i in range(4)]
        wall, cpu, own, gil = med[label]
        print(f"  {label}: {wall:.3f} s wall, {cpu:.3f} s CPU; the environment's own calls {own * 1e3:.1f} ms CPU, "
              f"{gil:.0f} GIL waits in them")
    equal = "are" if np.array_equal(images["A"], images["B"]) else "are NOT"
    print(f"  B / A: wall {med['B'][0] / med['A'][0]:.3f}, CPU {med['B'][1] / med['A'][1]:.3f}, own calls "
          f"{med['B'][2] / med['A'][2]:.3f}; the images {equal} equal to the bit")


def _voluntary_switches():
    """This thread's voluntary context switches so far (0 where the system does not count them per thread).

    Inside the environment's calls they are GIL waits: every NumPy call releases the GIL for its loop
    and takes it again after, and while the other render thread holds it this thread sleeps."""
    try:
        return resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw
    except (AttributeError, OSError):      # no resource module, or no RUSAGE_THREAD (not Linux)
        return 0


def _per_point(fn, points, repeat=7):
    """The least thread CPU nanoseconds per point of ``repeat`` calls of ``fn()`` (after one)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        start = time.thread_time()
        fn()
        best = min(best, time.thread_time() - start)
    return best / points * 1e9


def steps(sky):
    """The environment's steps on the frame's own points, thread CPU ns per point (module docstring)."""
    plain = scene(200_000, 960, 540)
    env = core.Environment(image=sky)
    lit = core.Scene(plain.meshes, plain.materials, plain.lights, plain.camera, ambient=plain.ambient,
                     environment=env, ambient_source="environment")
    calls, rays = [], []
    real_specular, real_background = envmap.environment_specular, envmap.background

    def recording_specular(model, params, normals, view_dirs, source, *args, **kwargs):
        calls.append((params, np.array(normals), np.array(view_dirs)))
        return real_specular(model, params, normals, view_dirs, source, *args, **kwargs)

    def recording_background(environment, directions):
        rays.append(np.array(directions))
        return real_background(environment, directions)

    envmap.environment_specular, envmap.background = recording_specular, recording_background
    try:
        core.render(lit, lighting="blinn_phong", shading="phong", threads=1)
    finally:
        envmap.environment_specular, envmap.background = real_specular, real_background
    model, block = "blinn_phong", envmap.LOOKUP_BLOCK
    k, m = sum(c[1].shape[1] for c in calls), sum(r.shape[1] for r in rays)
    print(f"the frame's environment work, one thread: {k} shading samples (blocks of {block} here), {m} background "
          "rays; thread CPU ns per point, the least of 7 runs")
    pieces = []                                   # the frame's samples cut into lookup blocks
    for params, n, v in calls:
        for a in range(0, n.shape[1], block):
            pieces.append((params.take(slice(a, a + block)), n[:, a:a + block], v[:, a:a + block]))
    prepared = []
    for params, n, v in pieces:
        n_v = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
        level = envmap.level_of(model, params, n_v.dtype)
        lookup = np.clip(level + envmap.view_narrowing(n_v), 0.0, envmap._MAX_LEVEL[model])
        r = 2 * n_v * n - v
        u, w = lat_long.direction_to_equirectangular_f32(r)
        whole = np.floor(lookup)
        table = envmap._pair_ladder(env, model, "beckmann", int(whole.min()), int(whole.max()), np.float32)
        prepared.append((params, n, v, n_v, level, lookup, r, u, w, whole.astype(np.intp), lookup - whole, table))
    out = np.empty((3, block), dtype=np.float32)

    def each(fn):
        return lambda: [fn(*p) for p in prepared]
    rows = [
        ("specular, the whole hook (environment_specular)",
         each(lambda pa, n, v, *_: envmap.environment_specular(model, pa, n, v, env))),
        ("  n.v and r = 2 (n.v) n - v",
         each(lambda pa, n, v, *_: 2 * (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]) * n - v)),
        ("  level of the lobe (log2 of s + 1)", each(lambda pa, *_: envmap.level_of(model, pa, np.float32))),
        ("  the lookup's level (view narrowing, log2 of n.v)",
         each(lambda pa, n, v, n_v, level, *_: np.clip(level + envmap.view_narrowing(n_v), 0.0, 80.0))),
        ("  r to (u, v) (polynomial atan2, acos)", each(lambda *p: lat_long.direction_to_equirectangular_f32(p[6]))),
        ("  the pair lookup: 4 corners x 2 levels x RGB", each(
            lambda *p: envmap._lookup_block(p[11][0], p[11][1], p[9], p[10], p[7], p[8], out[:, :len(p[7])]))),
        ("  the albedo A(level, n.v) (two table gathers, exp)",
         each(lambda pa, n, v, n_v, level, *_: envmap._albedo(model, "beckmann", level, n_v, np.asarray(pa.f0)))),
        ("SH irradiance E(n) (nine coefficients, float32)", each(lambda pa, n, *_: envmap.irradiance(env, n))),
    ]
    for label, fn in rows:
        print(f"  {label:60s} {_per_point(fn, k):6.1f} ns")
    camera = core.Renderer(lit, threads=1).surface().camera
    shown = core.render(lit, lighting="blinn_phong", shading="phong", threads=1)
    empty = np.flatnonzero(shown.triangle.reshape(-1) < 0)
    chunks = [empty[a:a + 32768] for a in range(0, len(empty), 32768)]
    print(f"  {'background, camera rays (float64)':60s} "
          f"{_per_point(lambda: [core.visibility.camera_ray_directions(camera, c) for c in chunks], m):6.1f} ns")
    print(f"  {'background, rays to (u, v) (float64 atan2, acos)':60s} "
          f"{_per_point(lambda: [lat_long.direction_to_equirectangular(r) for r in rays], m):6.1f} ns")
    print(f"  {'background, the whole lookup (envmap.background)':60s} "
          f"{_per_point(lambda: [envmap.background(env, r) for r in rays], m):6.1f} ns")
    rng = np.random.default_rng(0)
    x, y = rng.random(block, dtype=np.float32), rng.random(block, dtype=np.float32)
    t = np.empty(block, dtype=np.float32)
    pairs = np.zeros(1 << 17, dtype=np.dtype((np.void, 32)))
    index = np.sort(rng.integers(0, len(pairs) - 600, (4, block)), axis=1)
    got = np.zeros((4, block), dtype=pairs.dtype)           # zeros: the product below reads it before a gather
    print(f"NumPy's own cost here ({block} float32 points): ns per point of one pass")
    for label, fn in (("a product or sum, contiguous", lambda: np.multiply(x, y, out=t)),
                      ("a product of a strided channel (a record's R)",
                       lambda: np.multiply(got.view(np.float32).reshape(4, block, 8)[0, :, 0], y, out=t)),
                      ("log2", lambda: np.log2(x, out=t)), ("acos", lambda: np.arccos(x, out=t)),
                      ("atan2 (the C library)", lambda: np.arctan2(y, x, out=t)),
                      ("four 32-byte gathers, sorted indices", lambda: np.take(pairs, index, out=got, mode="clip"))):
        print(f"  {label:60s} {_per_point(fn, block, 50):6.2f} ns")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    parser.add_argument("--no-plot", action="store_true", help="do not write docs/images/lobe_energy.png")
    parser.add_argument("--only", choices=("prefilter", "frame", "steps"),
                        help="only the pre-filtering, the frame's figures or the frame's environment steps one by "
                             "one (implies --no-record --no-plot)")
    parser.add_argument("--threads", type=int, default=None,
                        help="the frame's render threads (default: all cores, as bench_render.py); 1 gives the "
                             "steadier CPU figures on a loaded machine (implies --no-record)")
    parser.add_argument("--against", metavar="OLD_TREE", default=None,
                        help="the frame with environment mapping of another checkout's core (A) and of this one "
                             "(B), alternating in one process, and whether their images are equal (implies "
                             "--no-record)")
    parser.add_argument("--repeat", type=int, default=9, help="rounds of --against (default 9)")
    args = parser.parse_args(argv)
    if args.against is not None:
        frame_against(hdr_sky(), args.against, args.threads, args.repeat)
        return
    if args.only:
        sky = hdr_sky()
        {"prefilter": prefiltering, "frame": lambda s: frame(s, args.threads), "steps": steps}[args.only](sky)
        return
    if args.threads is not None:
        args.no_record = True
    rows = energies()
    if not args.no_plot:
        plot(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "images",
                          "lobe_energy.png"))
    sky = hdr_sky()
    if not args.no_plot:
        picture(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "images",
                             "environment_mapping.png"), sky)
    rows += prefiltering(sky)
    rows += frame(sky, args.threads)
    if not args.no_record:
        record("environment", rows, note="Wall-clock seconds and CPU seconds (all threads); the albedo A is "
               f"(1/pi) int t dl of unit alpha_sp (core.envmap). Load average {os.getloadavg()[0]:.1f} on "
               f"{os.cpu_count()} cores while measured (wall times above the CPU times are other processes' "
               "share).", script="bench_environment.py",
               title="Environment mapping")


if __name__ == "__main__":
    main()
