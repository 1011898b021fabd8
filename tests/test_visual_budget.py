"""The face budget of object visuals: decimated copies keep their texture or colours and their
shape, are cached by content, and the env renders them in place of the source mesh."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from maniskill_tactile.cpu_env import make_cpu_env
from maniskill_tactile.objects.sources import resolve_object
from maniskill_tactile.objects.visuals import VISUAL_FILE, bounded_visual, decimated, with_visual_budget
from maniskill_tactile.scripted import ScriptedGrasp


def textured_sphere(seed: int = 0) -> trimesh.Trimesh:
    """An icosphere (5120 faces) with spherical texture coordinates and a random texture."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    x, y, z = (sphere.vertices / 0.03).T
    uv = np.stack([(np.arctan2(y, x) + np.pi) / (2 * np.pi), (z + 1) / 2], axis=1)
    image = Image.fromarray(np.random.default_rng(seed).integers(0, 255, (32, 32, 3), dtype=np.uint8))
    sphere.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return sphere


@pytest.mark.parametrize("budget", [64, 500, 2000])
def test_decimated_texture_keeps_the_budget_the_shape_and_the_nearest_uvs(budget):
    source = textured_sphere()
    light = decimated(source, budget)
    assert len(light.faces) <= budget
    np.testing.assert_allclose(light.bounds, source.bounds, atol=0.003)
    distance = np.linalg.norm(light.vertices[:, None] - source.vertices[None], axis=2)
    nearest = distance <= distance.min(1, keepdims=True) + 1e-12  # (new, source): ties included
    same_uv = (light.visual.uv[:, None] == source.visual.uv[None]).all(-1)
    assert (nearest & same_uv).any(1).all()  # each new vertex has a nearest source vertex's uv
    assert light.visual.material.image is source.visual.material.image


def test_decimated_vertex_colours_stay_on_their_side():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    red, blue = [255, 0, 0, 255], [0, 0, 255, 255]
    sphere.visual = trimesh.visual.ColorVisuals(vertex_colors=np.where(sphere.vertices[:, :1] > 0, red, blue))
    light = decimated(sphere, 300)
    side = light.vertices[:, 0]
    assert (light.visual.vertex_colors[side > 0.05] == red).all()
    assert (light.visual.vertex_colors[side < -0.05] == blue).all()


def test_bounded_visual_is_the_source_under_the_budget_and_a_cached_copy_over_it(tmp_path, monkeypatch):
    monkeypatch.setenv("MSTACTILE_CACHE", str(tmp_path / "cache"))
    source = tmp_path / "sphere.obj"
    textured_sphere().export(source)
    assert bounded_visual(source, 10_000) == source
    copy = bounded_visual(source, 500)
    assert copy.name == VISUAL_FILE and {p.suffix for p in copy.parent.iterdir()} >= {".obj", ".mtl"}
    loaded = trimesh.load(copy, force="mesh")
    assert len(loaded.faces) <= 500 and loaded.visual.kind == "texture"
    written = copy.stat().st_mtime_ns
    assert bounded_visual(source, 500) == copy and copy.stat().st_mtime_ns == written
    textured_sphere(seed=1).export(source)  # other content: another copy
    assert bounded_visual(source, 500) != copy


def test_spec_budget_replaces_only_the_visual(tmp_path, monkeypatch):
    monkeypatch.setenv("MSTACTILE_CACHE", str(tmp_path / "cache"))
    spec = resolve_object("random:302")  # 2092 faces
    light = with_visual_budget(spec, 512)
    assert light.visual_path != spec.visual_path and light.collision_path == spec.collision_path
    assert light.scale == spec.scale and light.density == spec.density
    assert with_visual_budget(spec, 4096) is spec and with_visual_budget(spec, None) is spec


def wrist_frame_near_the_object(max_faces):
    env = make_cpu_env(obs_mode="rgb", objects=("random:302",), object_max_visual_faces=max_faces,
                       randomize_texture=False, randomize_lighting=False)
    env.reset(seed=0)
    policy = ScriptedGrasp(env.unwrapped)
    policy.reset()
    for _ in range(35):  # reached above the object
        obs, *_ = env.step(policy.act()[0].numpy())
    env.close()
    return np.asarray(obs["sensor_data"]["hand_camera"]["rgb"], np.float64)


def test_the_env_renders_the_decimated_object_in_place_of_the_source(tmp_path, monkeypatch):
    monkeypatch.setenv("MSTACTILE_CACHE", str(tmp_path / "cache"))
    source, light = wrist_frame_near_the_object(None), wrist_frame_near_the_object(256)
    difference = np.abs(source - light)
    assert difference.max() > 0  # the coarser mesh is what was drawn
    assert difference.mean() < 2.0, difference.mean()  # and it looks like the source
