"""Perception shared by sim and real: heightmaps, change detection, image masks, depth noise."""

from twin.perception.change import PUSH_CHANGE_PIXELS, changed_pixels, push_change_threshold, scene_changed
from twin.perception.depth_noise import D415DepthNoise
from twin.perception.heightmap import DEFAULT_RESOLUTION, base_to_pixel, make_heightmaps, pixel_to_base
from twin.perception.masks import (
    MASK_KINDS,
    default_push_radii,
    grasp_mask,
    object_centres,
    object_mask,
    push_mask,
    segment_objects,
    table_level,
    workspace_is_empty,
)

__all__ = [
    "DEFAULT_RESOLUTION",
    "D415DepthNoise",
    "MASK_KINDS",
    "PUSH_CHANGE_PIXELS",
    "base_to_pixel",
    "changed_pixels",
    "default_push_radii",
    "grasp_mask",
    "make_heightmaps",
    "object_centres",
    "object_mask",
    "pixel_to_base",
    "push_change_threshold",
    "push_mask",
    "scene_changed",
    "segment_objects",
    "table_level",
    "workspace_is_empty",
]
