"""Perception shared by sim and real: heightmaps, change detection, image masks, depth noise."""

from twin.perception.change import PUSH_CHANGE_PIXELS, changed_pixels, push_change_threshold, scene_changed
from twin.perception.heightmap import base_to_pixel, make_heightmaps, pixel_to_base

__all__ = [
    "PUSH_CHANGE_PIXELS",
    "base_to_pixel",
    "changed_pixels",
    "make_heightmaps",
    "pixel_to_base",
    "push_change_threshold",
    "scene_changed",
]
