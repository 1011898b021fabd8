"""A start-up cost of SAPIEN's renderer that the task's scenes do not need."""

import functools

import numpy as np
import sapien

from mani_skill.sensors.camera import Camera


@functools.cache
def _zero_brdf_table() -> sapien.render.RenderTexture:
    return sapien.render.RenderTexture(np.zeros((1, 1, 4), np.float32), 2, "R32G32B32A32Sfloat")


def skip_brdf_table(cameras: list[Camera]):
    """Give the cameras a 1x1 zero BRDF lookup table instead of SAPIEN's default.

    SAPIEN's shaders weigh an environment map's reflections by a 512 x 512 BRDF lookup table
    that its renderer computes on a process's first picture: ~4 s on software Vulkan, most of
    an env's creation. The task's scenes set no environment map, and SAPIEN's default one is
    black, so the table only ever multiplies zero: with a zero table the pictures are the same
    to the bit (tests/test_env.py) and nothing is computed. A scene with an environment map
    must not use this.
    """
    for camera in cameras:
        for component in camera.camera._render_cameras:  # one per sub-scene
            component.set_texture("BRDFLUT", _zero_brdf_table())
