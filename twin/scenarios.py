"""Named, seeded scenes for the simulated cell: the paper's six test scenarios, the packed
arrangements and the random training scenes.

- static-easy / static-medium / static-hard: 4 / 6 / 10 random objects dropped and settled.
- dynamic-easy / dynamic-medium / dynamic-hard: the same counts, but objects move between actions:
  each is nudged with some probability (a random horizontal velocity, then physics until rest), and
  more cylinders lie on their side so that they roll.
- packed-<name>: a shipped arrangement (twin/data/arrangements/<name>.json) of touching objects.
- random-N, N = 1..16: N random objects, for training.
- a path to a twin-arrangement/1 JSON file (twin.sim.arrangements): that arrangement, static.

A scenario plus a seed fixes the scene bit for bit (twin.sim.world.SimWorld.reset).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.errors import ConfigError
from twin.sim.arrangements import list_arrangements, load_arrangement
from twin.sim.objects import ObjectSpec, Shape, random_objects
from twin.types import Workspace

MAX_RANDOM_OBJECTS = 16


@dataclass(frozen=True)
class Scenario:
    """How to build a scene and whether (and how hard) objects move between actions."""

    name: str
    description: str
    num_objects: int
    dynamic: bool = False
    arrangement: str | None = None  # a shipped arrangement's name or a file's path; None = random
    lying_probability: float = 0.3  # chance that a random cylinder lies on its side
    shape_weights: tuple[tuple[Shape, float], ...] = ()  # relative shape odds (uniform if empty)
    perturb_probability: float = 0.0  # chance per object of a nudge between actions
    perturb_speed: tuple[float, float] = (0.0, 0.0)  # nudge speed range, m/s

    def draw_objects(self, rng: np.random.Generator) -> list[ObjectSpec]:
        """The random objects of this scenario (not for arrangements)."""
        return random_objects(self.num_objects, rng, dict(self.shape_weights) or None, self.lying_probability)


_COUNTS = {"easy": 4, "medium": 6, "hard": 10}
# Dynamic scenes: more cylinders (and lying ones) so that rolling happens; a harder level nudges
# more objects. A nudge of 0.3..0.55 m/s slides a block ~1..3 cm on wood (mu 0.5); lying cylinders
# get a third of it, which rolls them a similar distance.
_DYNAMIC_PERTURB = {"easy": 0.25, "medium": 0.35, "hard": 0.5}
_ROLLING_WEIGHTS: tuple[tuple[Shape, float], ...] = (
    ("cube", 1.0), ("cuboid", 1.0), ("cylinder", 2.0), ("prism", 1.0), ("arch", 1.0))


def _build_registry() -> dict[str, Scenario]:
    scenarios: dict[str, Scenario] = {}
    for level, count in _COUNTS.items():
        scenarios[f"static-{level}"] = Scenario(
            f"static-{level}", f"{count} random objects, still between actions", count)
        scenarios[f"dynamic-{level}"] = Scenario(
            f"dynamic-{level}", f"{count} random objects, nudged and rolling between actions", count,
            dynamic=True, lying_probability=0.7, shape_weights=_ROLLING_WEIGHTS,
            perturb_probability=_DYNAMIC_PERTURB[level], perturb_speed=(0.3, 0.55))
    for name in list_arrangements():
        arrangement = load_arrangement(name)
        scenarios[f"packed-{name}"] = Scenario(
            f"packed-{name}", arrangement.description or f"arrangement {name}", len(arrangement.objects),
            arrangement=name)
    for n in range(1, MAX_RANDOM_OBJECTS + 1):
        scenarios[f"random-{n}"] = Scenario(f"random-{n}", f"{n} random objects (training)", n)
    return scenarios


SCENARIOS: dict[str, Scenario] = _build_registry()


def get_scenario(name: str, workspace: Workspace | None = None) -> Scenario:
    """The scenario called `name`, or, for a path to a `twin-arrangement/1` JSON file (one ending in
    .json, or an existing file), a static scene of that arrangement named by the path (so that the
    name finds it again: `twin train` stores it, resume and eval look it up). ConfigError listing the
    valid names, or naming the file and its fault; with `workspace`, also when it does not fit."""
    if name in SCENARIOS:
        return SCENARIOS[name]
    if name.endswith(".json") or Path(name).is_file():
        arrangement = load_arrangement(Path(name), workspace)
        return Scenario(name, arrangement.description or f"arrangement file {name}", len(arrangement.objects),
                        arrangement=name)
    raise ConfigError(f"unknown scenario {name!r}; expected a twin-arrangement/1 JSON file or one of: "
                      f"{', '.join(SCENARIOS)}")
