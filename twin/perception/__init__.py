"""Perception shared by sim and real: heightmaps, change detection, image masks, depth noise."""

from twin.perception.heightmap import base_to_pixel, make_heightmaps, pixel_to_base

__all__ = ["base_to_pixel", "make_heightmaps", "pixel_to_base"]
