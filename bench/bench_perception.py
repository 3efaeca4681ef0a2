"""Benchmark of twin.perception: speed of heightmaps, masks and depth noise, and how well objects are
found in rendered scenes of the simulated cell (against MuJoCo's ground-truth segmentation).

    .venv/bin/python bench/bench_perception.py [--repeats 50] [--seeds 5] [--out FILE.json]

Timings are medians over `repeats` calls on a rendered 640x480 frame of the cell (static-hard,
10 objects). Segmentation is scored per scene: objects present (ground truth, >= 45 heightmap px),
objects with exactly one centre, duplicates (extra centres on one object), missed objects, and
centres off their object (plain centroid and on-object variant); "dynamic-hard+nudged" is that
scene after 3 strong random nudges (seeded). Finally an isolated cube is pushed, in the physics,
from the push ring's inner and outer edge towards it at 8 angles. Not a test: it prints and saves.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from benchlib import RESULTS_DIR, write_result  # noqa: E402

from twin.config import load_cell_config  # noqa: E402
from twin.env import CellEnv  # noqa: E402
from twin.kinematics import Kinematics  # noqa: E402
from twin.perception import (  # noqa: E402
    MASK_KINDS,
    D415DepthNoise,
    base_to_pixel,
    grasp_mask,
    make_heightmaps,
    object_centres,
    pixel_to_base,
    push_mask,
)
from twin.scenarios import Scenario  # noqa: E402
from twin.sim.arm import SimArm  # noqa: E402
from twin.sim.arrangements import list_arrangements  # noqa: E402
from twin.sim.camera import SimCamera  # noqa: E402
from twin.sim.render import RGBDRenderer  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402
from twin.types import Primitive, RGBDFrame  # noqa: E402

SCENES = [
    "static-easy",
    "static-medium",
    "static-hard",
    "dynamic-hard",
    "random-12",
    "random-16",
    *(f"packed-{name}" for name in list_arrangements()),
    "dynamic-hard+nudged",  # dynamic-hard after 3 strong nudges: objects pressed together, rolled
]
NUDGES = 3


def median_ms(fn, repeats: int) -> dict[str, float]:
    """Median wall and CPU (this process) milliseconds: on a shared, loaded machine the CPU time
    is the steadier figure, the wall time is what a caller waits."""
    fn()  # warm caches
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {"wall": float(np.median(wall) * 1e3), "cpu": float(np.median(cpu) * 1e3)}


def ground_truth_heightmap(
    world: SimWorld, renderer: RGBDRenderer, depth: np.ndarray, workspace
) -> np.ndarray:
    """Object index (1..N, 0 = none) per heightmap cell, binned exactly like the heightmap."""
    seg = renderer.render_segmentation(world.data)
    body_to_index = np.zeros(world.model.nbody, np.uint8)
    for i, name in enumerate(world.object_names):
        body_to_index[world.object_body_ids[name]] = i + 1
    index = np.where(seg >= 0, body_to_index[world.model.geom_bodyid[np.maximum(seg, 0)]], 0).astype(np.uint8)
    frame = RGBDFrame(np.repeat(index[..., None], 3, axis=2), depth, renderer.intrinsics, 0.0)
    return make_heightmaps(frame, world.camera_pose, workspace).color[..., 0]


def score_scene(gt: np.ndarray, depth_hm: np.ndarray, color_hm: np.ndarray) -> dict:
    present = [int(i) for i in np.unique(gt) if i and np.count_nonzero(gt == i) >= 45]
    result = {"objects": len(present)}
    for method in ("centroid", "on-object"):
        hits = [int(gt[c]) for c in object_centres(depth_hm, color_hm, method)]
        result[method] = {
            "centres": len(hits),
            "one_centre": sum(hits.count(i) == 1 for i in present),
            "duplicates": sum(max(hits.count(i) - 1, 0) for i in present),
            "missed": sum(i not in hits for i in present),
            "off_object": hits.count(0),
        }
    return result


def pushes_from_the_ring(config, directions: int = 8) -> list[dict]:
    """Push an isolated 25 mm cube from the push ring's inner and outer edge towards it, in the
    physics, for `directions` push angles: how far it moved, and whether the push counted."""
    world = SimWorld(config)
    camera = SimCamera(world, noise=True, seed=0)
    env = CellEnv(SimArm(world), camera, config, Kinematics(config.robot.tcp_offset), world)
    cube = {"shape": "cube", "size": [0.025] * 3, "pose": [0.0, 0.42, 0.0], "color": [0.8, 0.2, 0.2]}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cube.json"
        path.write_text(json.dumps({"format": "twin-arrangement/1", "objects": [cube]}))
        scene = Scenario("cube", "one cube", 1, arrangement=str(path))
        for k in range(directions):
            phi = k * 2 * np.pi / directions
            for edge in ("inner", "outer"):
                hm = env.reset(scene, seed=0).heightmaps
                start = world.object_poses()["obj_00"][:3, 3].copy()
                ring = push_mask(hm.depth, "centre", resolution=hm.resolution)
                behind = [
                    (start[0] - t * np.cos(phi), start[1] - t * np.sin(phi)) for t in np.arange(0, 0.08, 5e-4)
                ]
                on_ring = [p for p in behind if ring[base_to_pixel(*p, hm.workspace)]]
                x, y = on_ring[0] if edge == "inner" else on_ring[-1]
                z = pixel_to_base(*base_to_pixel(x, y, hm.workspace), hm)[2]
                outcome = env.step(Primitive("push", (x, y, z), phi)).outcome
                moved = world.object_poses()["obj_00"][:3, 3] - start
                rows.append(
                    {
                        "phi_deg": float(np.degrees(phi)),
                        "edge": edge,
                        "start_from_centre_mm": float(np.hypot(x - start[0], y - start[1]) * 1e3),
                        "moved_along_mm": float((moved[0] * np.cos(phi) + moved[1] * np.sin(phi)) * 1e3),
                        "moved_z_mm": float(moved[2] * 1e3),
                        "success": bool(outcome.success),
                        "changed_pixels": outcome.changed_pixels,
                    }
                )
                print(f"push from ring {edge:5s} phi {np.degrees(phi):5.1f}: {rows[-1]}", flush=True)
    camera.close()
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "perception.json")
    args = parser.parse_args()
    cv2.setNumThreads(1)

    config = load_cell_config()
    workspace = config.workspace.bounds
    world = SimWorld(config, seed=0)

    world.reset("static-hard", seed=0)
    with RGBDRenderer(world.model, "d415", config.camera.width, config.camera.height) as renderer:
        rgb, clean = renderer.render(world.data)
        backend = renderer.backend
    noise = D415DepthNoise(config.camera.baseline, config.camera.fx, seed=0)
    frame = RGBDFrame(rgb, noise.apply(clean, rgb), config.camera.intrinsics, 0.0)
    hm = make_heightmaps(frame, world.camera_pose, workspace)
    timings = {
        "heightmap_640x480_to_224": median_ms(
            lambda: make_heightmaps(frame, world.camera_pose, workspace), args.repeats
        ),
        "depth_noise_640x480": median_ms(lambda: noise.apply(clean, rgb), args.repeats),
        "object_centres": median_ms(lambda: object_centres(hm.depth, hm.color), args.repeats),
        "object_centres_on_object": median_ms(
            lambda: object_centres(hm.depth, hm.color, "on-object"), args.repeats
        ),
    }
    for kind in MASK_KINDS:
        timings[f"grasp_mask_{kind}"] = median_ms(
            lambda k=kind: grasp_mask(hm.depth, k, hm.color), args.repeats
        )
        timings[f"push_mask_{kind}"] = median_ms(lambda k=kind: push_mask(hm.depth, k), args.repeats)
    for name, ms in timings.items():
        print(f"{name:32s} wall {ms['wall']:7.2f} ms  cpu {ms['cpu']:7.2f} ms (medians of {args.repeats})")

    scenes = []
    for name in SCENES:
        for seed in range(args.seeds):
            world.reset(name.split("+")[0], seed=seed)
            if name.endswith("+nudged"):
                nudge_rng = np.random.default_rng(seed)
                for _ in range(NUDGES):
                    world.perturb(nudge_rng, probability=0.8, speed=(0.2, 0.4))
            with RGBDRenderer(world.model, "d415", config.camera.width, config.camera.height) as renderer:
                rgb, clean = renderer.render(world.data)
                gt = ground_truth_heightmap(world, renderer, clean, workspace)
            noisy = D415DepthNoise(config.camera.baseline, config.camera.fx, seed=seed).apply(clean, rgb)
            hm = make_heightmaps(
                RGBDFrame(rgb, noisy, config.camera.intrinsics, 0.0), world.camera_pose, workspace
            )
            scenes.append({"scene": name, "seed": seed, **score_scene(gt, hm.depth, hm.color)})
            s, c = scenes[-1], scenes[-1]["centroid"]
            print(
                f"{name:28s} seed {seed}: {s['objects']:2d} objects, one centre {c['one_centre']:2d}, "
                f"dup {c['duplicates']}, missed {c['missed']}, "
                f"off {c['off_object']} (on-object off {s['on-object']['off_object']})",
                flush=True,
            )
    total = sum(s["objects"] for s in scenes)
    summary = {
        method: {
            key: sum(s[method][key] for s in scenes)
            for key in ("centres", "one_centre", "duplicates", "missed", "off_object")
        }
        for method in ("centroid", "on-object")
    }
    for method in summary:
        summary[method]["one_centre_rate"] = summary[method]["one_centre"] / total
    print(f"objects {total}: centroid {summary['centroid']}; on-object {summary['on-object']}")

    pushes = pushes_from_the_ring(config)
    for edge in ("inner", "outer"):
        moved = [r["moved_along_mm"] for r in pushes if r["edge"] == edge]
        ok = sum(r["success"] for r in pushes if r["edge"] == edge)
        print(
            f"pushes from the ring's {edge} edge: moved {min(moved):.1f}..{max(moved):.1f} mm, "
            f"{ok}/{len(moved)} counted as successful"
        )

    result = {
        "benchmark": "perception",
        "render_backend": backend,
        "repeats": args.repeats,
        "seeds": list(range(args.seeds)),
        "timings_ms_median": timings,  # {"wall": ..., "cpu": ...} per step
        "segmentation": {"objects": total, "scenes": len(scenes), "summary": summary, "per_scene": scenes},
        "pushes_from_ring": pushes,
    }
    write_result(args.out, result)
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
