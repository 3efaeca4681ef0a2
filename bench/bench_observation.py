"""Benchmark: one observation of the simulated cell = render 640x480 RGB-D + the 224x224 heightmaps.

Prints a table and writes bench/results/observation.json (machine, versions, seeds, medians over
several runs). Targets from the issue: observation median < 30 ms, process RSS < 500 MB.

    .venv/bin/python bench/bench_observation.py [--runs 60] [--seeds 0 1 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from benchlib import RESULTS_DIR, write_result  # noqa: E402

from twin.config import load_cell_config  # noqa: E402
from twin.perception import make_heightmaps  # noqa: E402
from twin.sim.camera import SimCamera  # noqa: E402
from twin.sim.render import gl_available  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402

RESULTS = RESULTS_DIR / "observation.json"
SCENARIO = "static-hard"


def rss_mb() -> float:
    """Current resident set size of this process (Linux /proc), MB."""
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def time_ms(fn, runs: int) -> list[tuple[float, float]]:
    """(wall, process CPU) milliseconds per call. CPU time counts every thread of this process
    (llvmpipe's, the ray caster's) and is what the call costs on a machine that others share."""
    fn()  # warm-up (allocations, GL state)
    samples = []
    for _ in range(runs):
        wall, cpu = time.perf_counter(), time.process_time()
        fn()
        samples.append(((time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3))
    return samples


def summary(samples: list[tuple[float, float]]) -> dict:
    wall = [w for w, _ in samples]
    cpu = [c for _, c in samples]
    return {"median_ms": float(np.median(wall)), "p90_ms": float(np.percentile(wall, 90)),
            "min_ms": float(np.min(wall)), "cpu_median_ms": float(np.median(cpu)), "runs": len(samples)}


def bench_backend(config, backend: str, seeds: list[int], runs: int) -> dict:
    ws = config.workspace
    world = SimWorld(config)
    parts: dict[str, list[tuple[float, float]]] = {
        "render": [], "render_noise": [], "heightmap": [], "observation": []}
    for seed in seeds:
        world.reset(SCENARIO, seed=seed)
        clean = SimCamera(world, noise=False, backend=backend)
        noisy = SimCamera(world, noise=True, seed=seed, backend=backend)
        frame = noisy.read()
        parts["render"] += time_ms(clean.read, runs)
        parts["render_noise"] += time_ms(noisy.read, runs)
        parts["heightmap"] += time_ms(lambda f=frame: make_heightmaps(f, world.camera_pose, ws.bounds,
                                                                      ws.heightmap_size), runs)
        parts["observation"] += time_ms(lambda cam=noisy: make_heightmaps(cam.read(), world.camera_pose,
                                                                          ws.bounds, ws.heightmap_size), runs)
        clean.close()
        noisy.close()
    return {name: summary(samples) for name, samples in parts.items()}


def bench_scene(config, seeds: list[int]) -> dict:
    world = SimWorld(config)
    resets = {}
    for scenario in ("static-hard", "random-16", "packed-cubes-3x3"):
        samples = []
        for seed in seeds:
            samples += time_ms(lambda s=scenario, k=seed: world.reset(s, seed=k), 1)
        resets[scenario] = summary(samples)
    world.reset(SCENARIO, seed=seeds[0])
    steps = 2000
    start = time.perf_counter()
    world.step(steps)
    wall = time.perf_counter() - start
    return {"reset": resets, "physics_steps_per_s": steps / wall,
            "real_time_factor": steps * world.model.opt.timestep / wall}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=60, help="timed runs per seed and part")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--raycast-runs", type=int, default=5, help="runs per seed for the no-GL backend")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    config = load_cell_config()
    backends = {}
    if gl_available():
        backends["gl"] = bench_backend(config, "gl", args.seeds, args.runs)
    backends["raycast"] = bench_backend(config, "raycast", args.seeds, args.raycast_runs)
    scene = bench_scene(config, args.seeds)
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result = {
        "benchmark": "observation: SimCamera.read (640x480 RGB-D, D415 noise) + make_heightmaps (224x224)",
        "scenario": SCENARIO,
        "seeds": args.seeds,
        "runs_per_seed": {"gl": args.runs, "raycast": args.raycast_runs},
        "load_average_1_5_15min": os.getloadavg(),
        "backends": backends,
        "scene": scene,
        "rss_mb": {"now": rss_mb(), "peak": peak_rss},
        "targets": {"observation_median_ms": 30.0, "rss_mb": 500.0},
    }
    write_result(args.out, result)
    print(f"{'backend':<8} {'part':<13} {'median ms':>9} {'p90 ms':>8} {'cpu ms':>8}")
    for backend, parts in backends.items():
        for part, stats in parts.items():
            print(f"{backend:<8} {part:<13} {stats['median_ms']:9.1f} {stats['p90_ms']:8.1f} "
                  f"{stats['cpu_median_ms']:8.1f}")
    for scenario, stats in scene["reset"].items():
        print(f"reset {scenario:<18} {stats['median_ms']:9.1f} ms")
    print(f"physics {scene['physics_steps_per_s']:.0f} steps/s "
          f"(real-time factor {scene['real_time_factor']:.1f})")
    print(f"RSS now {result['rss_mb']['now']:.0f} MB, peak {peak_rss:.0f} MB -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
