"""The taxel model (maniskill_tactile.tactile): properties over many random contacts.

The fingers and objects are built here from the real sensing points and the real surface
sampling (no simulation), so hundreds of contacts take seconds. The exact signed distance of
each sensing point to the mesh (trimesh) is the reference the model's gap estimate must follow.
Two tests at the end check the same properties in the real env.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from maniskill_tactile.objects.geometry import surface_samples
from maniskill_tactile.robot.taxels import ROWS, X_HALF, Z_HIGH, Z_LOW, sensing_points
from maniskill_tactile.rotations import quaternion_to_matrix
from maniskill_tactile.tactile import CONTACT_GAP, SKIN_INDENTATION, taxel_field, taxel_weights

HEIGHT = 1.0  # m: contacts are built this far above the table, so only the object touches
TCP_Z = 45e-3  # the TCP's height in the finger frame
PAD = list(range(15))  # inner pad taxel ids: 3 columns x 5 rows
# The gap is estimated from the surface samples (SURFACE_SPACING apart). Inside the object, from
# their tangent planes, which sag by about c^2 / (2 r) on a surface of curvature radius r (c: the
# samples' covering radius): measured <= 0.15 mm on these shapes over 480 presses; tolerance 0.3 mm
# of the 1 mm skin. Outside, within a spacing of a corner or a rim, it reads up to 0.73 mm short
# (the planes of the faces meeting there all fall short of the corner's distance): 0.8 mm.
GAP_TOLERANCE = 0.3e-3
CORNER_TOLERANCE = 0.8e-3


def fingers(width: float) -> torch.Tensor:
    """(2, 50, 3) sensing points of a gripper opened to `width`, TCP at (0, 0, HEIGHT): the left
    pad's inner face is the plane y = width / 2 (facing -y), the right one's y = -width / 2."""
    points = torch.as_tensor(sensing_points()).clone()
    points[0, :, 1] += width / 2
    points[1, :, 1] -= width / 2
    points[..., 2] += HEIGHT - TCP_Z
    return points


def shapes() -> dict[str, trimesh.Trimesh]:
    return {
        "sphere r10": trimesh.creation.icosphere(subdivisions=3, radius=0.010),
        "sphere r25": trimesh.creation.icosphere(subdivisions=3, radius=0.025),
        "rod r5": trimesh.creation.cylinder(radius=0.005, height=0.06, sections=48),
        "rod r12": trimesh.creation.cylinder(radius=0.012, height=0.05, sections=48),
        "box": trimesh.creation.box(extents=[0.03, 0.05, 0.04]),
        "small box": trimesh.creation.box(extents=[0.008, 0.012, 0.03]),
        "capsule": trimesh.creation.capsule(radius=0.008, height=0.03),
        "torus": trimesh.creation.torus(major_radius=0.02, minor_radius=0.007, major_sections=24,
                                        minor_sections=12),
    }


def press(mesh: trimesh.Trimesh, rng: np.random.Generator, flat: bool = False) -> np.ndarray:
    """A 4x4 pose of the mesh at a random orientation, pushed 0.2-2 mm into the left pad at a
    random spot. `flat`: only a random turn about the pad's normal (a box then lies flat on the
    pad, and its edges cross the pad where it is smaller)."""
    rotation = Rotation.from_euler("y", rng.uniform(0, 2 * np.pi)) if flat else Rotation.random(random_state=rng)
    pose = np.eye(4)
    pose[:3, :3] = rotation.as_matrix()
    vertices = mesh.vertices @ pose[:3, :3].T
    top = vertices[np.argmax(vertices[:, 1])]
    spot = np.array([rng.uniform(-X_HALF, X_HALF), 0.0, rng.uniform(Z_LOW, Z_HIGH) - TCP_Z + HEIGHT])
    if flat:
        top = np.array([0.0, top[1], 0.0])  # the face's middle
        spot[[0, 2]] = rng.uniform(-1, 1, 2) * [X_HALF, (Z_HIGH - Z_LOW) / 2] + [0, (Z_HIGH + Z_LOW) / 2 - TCP_Z + HEIGHT]
    spot[1] = WIDTH / 2 + rng.uniform(0.2e-3, 2e-3)
    pose[:3, 3] = spot - top
    return pose


WIDTH = 0.07  # the right finger is then far from every shape: only the left one is pressed


def signed_gap(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Exact signed distance of points (M, 3) to a closed mesh, negative inside: the distance
    to the nearest triangle (its face or one of its edges), the sign from the winding number."""
    p = points[:, None, None, :]
    tri = mesh.triangles[None]  # (1, F, 3, 3)
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    normal = mesh.face_normals[None]
    height = np.einsum("mfi,fi->mf", points[:, None] - a, normal[0])
    foot = points[:, None] - height[..., None] * normal
    inside = np.ones(height.shape, dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):  # the foot lies on the inner side of every edge
        inside &= np.einsum("mfi,mfi->mf", np.cross(v - u, foot - u), np.broadcast_to(normal, foot.shape)) >= 0
    distance = np.where(inside, np.abs(height), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        edge = v - u
        t = np.clip(np.einsum("mfi,mfi->mf", p[:, :, 0] - u, np.broadcast_to(edge, foot.shape))
                    / np.einsum("mfi,mfi->mf", edge, edge), 0, 1)
        distance = np.minimum(distance, np.linalg.norm(p[:, :, 0] - u - t[..., None] * edge, axis=-1))
    r = tri - p  # (M, F, 3, 3) vertices seen from each point
    length = np.linalg.norm(r, axis=-1)
    ra, rb, rc = r[..., 0, :], r[..., 1, :], r[..., 2, :]
    la, lb, lc = length[..., 0], length[..., 1], length[..., 2]
    numerator = np.einsum("mfi,mfi->mf", ra, np.cross(rb, rc))
    denominator = (la * lb * lc + np.einsum("mfi,mfi->mf", ra, rb) * lc + np.einsum("mfi,mfi->mf", rb, rc) * la
                   + np.einsum("mfi,mfi->mf", rc, ra) * lb)
    winding = np.arctan2(numerator, denominator).sum(axis=1) / (2 * np.pi)
    return np.where(winding > 0.5, -1.0, 1.0) * distance.min(axis=1)


def model_and_exact(mesh: trimesh.Trimesh, pose: np.ndarray, points: torch.Tensor, samples=None):
    """The model's weights and the exact bed-of-springs weights (from the true signed distance)
    of the mesh at `pose` and the fingers' sensing points (2, 50, 3), and the true gaps."""
    samples = surface_samples(mesh) if samples is None else samples
    rotation = torch.as_tensor(pose[:3, :3], dtype=torch.float32)
    position = torch.as_tensor(pose[:3, 3], dtype=torch.float32)
    world_samples = torch.as_tensor(samples[0]) @ rotation.T + position
    world_normals = torch.as_tensor(samples[1]) @ rotation.T
    weights = taxel_weights(points[None], world_samples[None], world_normals[None])[0]
    local = ((points.reshape(-1, 3) - position) @ rotation).double().numpy()
    # Only points near the mesh can be pressed: the others are given a gap of 1 m (faster).
    near = np.all((local > mesh.bounds[0] - 0.005) & (local < mesh.bounds[1] + 0.005), axis=1)
    gap = np.ones(len(local))
    gap[near] = signed_gap(mesh, local[near])
    gap = torch.as_tensor(gap, dtype=torch.float32).reshape(points.shape[:2])
    deepest = gap.amin(dim=-1, keepdim=True)
    exact = (SKIN_INDENTATION - (gap - deepest)).clamp(min=0) * (deepest < CONTACT_GAP)
    return weights, exact, gap


def random_presses(count: int, seed: int):
    rng = np.random.default_rng(seed)
    points = fingers(WIDTH)
    for name, mesh in shapes().items():
        samples = surface_samples(mesh)
        for i in range(count):
            flat = name.endswith("box") and i % 2 == 0
            yield name, *model_and_exact(mesh, press(mesh, rng, flat), points, samples)


@pytest.fixture(scope="module")
def presses():
    return list(random_presses(count=15, seed=0))


def test_weights_follow_the_true_penetration(presses):
    """Each taxel's weight is the exact bed-of-springs weight within the tolerances."""
    errors = {}
    for name, weights, exact, gap in presses:
        assert exact[0].max() > 0, f"{name}: the press missed the pad"
        error = (weights - exact).abs()
        inside, outside = errors.get(name, (0.0, 0.0))
        errors[name] = (max(inside, float(torch.where(gap < 0, error, 0).max())),
                        max(outside, float(torch.where(gap >= 0, error, 0).max())))
    print({k: f"inside {a * 1e3:.3f} mm, outside {b * 1e3:.3f} mm" for k, (a, b) in errors.items()})
    assert max(a for a, _ in errors.values()) <= GAP_TOLERANCE
    assert max(b for _, b in errors.values()) <= CORNER_TOLERANCE


def test_a_deeper_taxel_never_carries_less(presses):
    """Over every pair of taxels of a finger: deeper (by more than the tolerance) -> no less load."""
    for name, weights, _, gap in presses:
        for f in range(2):
            deeper = gap[f][:, None] < gap[f][None, :] - GAP_TOLERANCE  # i deeper than j
            lighter = weights[f][:, None] < weights[f][None, :]
            assert not (deeper & lighter).any(), f"{name}: a deeper taxel carries less"


def test_no_load_past_the_object_edges(presses):
    """A taxel whose skin the object does not reach (true gap more than the skin's indentation
    above the finger's deepest point) carries nothing: the model does not reach past edges."""
    for name, weights, _, gap in presses:
        unreached = gap - gap.amin(dim=-1, keepdim=True) > SKIN_INDENTATION + CORNER_TOLERANCE
        assert unreached.any() and weights[unreached].abs().max() == 0, name


def test_shares_sum_to_the_net_force(presses):
    generator = torch.Generator().manual_seed(0)
    for name, weights, _, _ in presses:
        force = torch.randn(1, 2, 3, generator=generator) * 20
        field = taxel_field(force, weights[None])
        touched = weights.sum(dim=-1) > 0
        assert torch.allclose(field[0].sum(dim=1)[touched], force[0][touched], atol=1e-4), name
        assert field[0][~touched].abs().max() == 0


def _pad_centroid(weights: torch.Tensor) -> np.ndarray:
    """Load-weighted mean (x, z) of the left inner pad's sensing points, finger frame."""
    points = torch.as_tensor(sensing_points())[0, PAD][:, [0, 2]]
    load = weights[0, PAD]
    return (load[:, None] * points).sum(0).numpy() / float(load.sum())


@pytest.mark.parametrize("radius", [0.006, 0.015])
def test_the_pattern_moves_with_the_contact(radius):
    """A sphere slid by a taxel's pitch (6 mm) over the pad: the load's centroid follows it, and
    stays under it."""
    rng = np.random.default_rng(1)
    points = fingers(WIDTH)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    samples, normals = (torch.as_tensor(a)[None] for a in surface_samples(sphere))
    row_pitch = (Z_HIGH - Z_LOW) / ROWS
    low, high = np.array([-5e-3, Z_LOW + 3e-3]), np.array([5e-3, Z_HIGH - 3e-3])
    for _ in range(20):
        start, step = rng.uniform(low, high), np.zeros(2) + 1
        while not np.all((low <= start + step) & (start + step <= high)):
            step = rng.normal(size=2)
            step *= 6e-3 / np.linalg.norm(step)
        centroids = []
        for spot in (start, start + step):
            centre = torch.tensor([spot[0], WIDTH / 2 - radius + 1e-3, spot[1] - TCP_Z + HEIGHT], dtype=torch.float32)
            weights = taxel_weights(points[None], samples + centre, normals)[0]
            centroids.append(_pad_centroid(weights))
            assert np.linalg.norm(centroids[-1] - spot) < row_pitch  # under the contact
        moved = centroids[1] - centroids[0]
        assert moved @ step > 0.3 * step @ step  # in the contact's direction


@pytest.mark.parametrize("name", ["sphere r10", "sphere r25", "rod r5", "rod r12", "box"])
def test_a_mirror_symmetric_grasp_gives_mirror_symmetric_patterns(name):
    """An object symmetric about the plane between the fingers, squeezed at a random spot and
    turn about the closing axis: each taxel's share of its finger's force is the same on both
    fingers within 10 points (the object's surface samples are not symmetric themselves)."""
    rng = np.random.default_rng(2)
    mesh = shapes()[name]
    for _ in range(10):
        pose = trimesh.transformations.rotation_matrix(rng.uniform(0, np.pi), [0, 1, 0])
        if name.startswith("rod"):  # lying across the pad, closing axis through its middle
            pose = pose @ trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
        half = (mesh.vertices @ pose[:3, :3].T)[:, 1].max()
        pose[:3, 3] = [rng.uniform(-4e-3, 4e-3), 0.0, rng.uniform(-5e-3, 5e-3) + HEIGHT]
        weights, _, _ = model_and_exact(mesh, pose, fingers(2 * half - rng.uniform(0.4e-3, 3e-3)))
        shares = weights / weights.sum(dim=-1, keepdim=True)
        assert (shares[0] - shares[1]).abs().max() <= 0.10, name


def test_a_flat_face_loads_in_depth_order():
    """The issue's case: on a flat face, penetrations 0.5 / 1.25 / 2 / 3 mm load in that order."""
    points = torch.zeros(1, 2, 4, 3)
    points[0, :, :, 1] = -torch.tensor([0.5e-3, 1.25e-3, 2e-3, 3e-3])  # inside the face y = 0
    points[0, :, :, 0] = torch.arange(4) * 5e-3
    points[..., 2] = HEIGHT
    face = trimesh.creation.box(extents=[0.1, 0.02, 0.1])
    face.apply_translation([0, -0.01, HEIGHT])
    samples, normals = (torch.as_tensor(a)[None] for a in surface_samples(face))
    weights = taxel_weights(points, samples, normals)[0, 0]
    assert torch.all(weights[1:] >= weights[:-1]) and weights[-1] == SKIN_INDENTATION


# ------------------------------------------------------------------ in the real env
def _hold(env, object_id_index: int, seed: int):
    """Reset on one object, grasp it with the TCP at its centre, return (field, true gaps)."""
    from mani_skill.utils.structs.pose import Pose

    base = env.unwrapped
    env.reset(seed=seed, options=dict(reconfigure=True, object_index=object_id_index))
    centre = base.obj.pose.p.clone()
    down = base.agent.tcp.pose.q
    hold = base._hold_action()
    for height, width in ((0.12, 0.08), (0.0, 0.08), (0.0, 0.0)):
        arm, ok = base.arm_ik.solve(Pose.create_from_pq(centre + torch.tensor([0, 0, height]), down),
                                    base.agent.robot.get_qpos())
        assert ok.all()
        for _ in range(15):
            env.step(torch.cat([arm, torch.full_like(hold[:, 7:], width)], dim=1))
    return base


def test_real_env_grasp_of_a_sphere_is_mirror_symmetric_and_depth_ordered():
    env = gym.make("TactileGrasp-v1", objects=["sphere:0.02", "cylinder:0.015x0.08"], randomize_texture=False,
                   randomize_lighting=False)
    for index in range(2):
        base = _hold(env, index, seed=index)
        field = base.tactile_field()[0]
        load = field.norm(dim=-1)
        assert load.sum(dim=1).min() > 1.0  # both fingers squeeze
        shares = load / load.sum(dim=1, keepdim=True)
        print(f"object {index}: largest left/right share difference {float((shares[0] - shares[1]).abs().max()):.3f}")
        assert (shares[0] - shares[1]).abs().max() <= 0.15
        # deeper in the object (exact distance to the primitive) -> no less load
        spec = base.object_specs[index]
        mesh = spec.mesh()
        pose = base.obj.pose
        points = torch.einsum("fij,fpj->fpi", _rotation(base.finger_links), base.local_sensing_points)
        points = points + torch.stack([link.pose.p[0] for link in base.finger_links])[:, None]
        local = (points.reshape(-1, 3) - pose.p[0]) @ _quat_matrix(pose.q[0])
        gap = torch.as_tensor(signed_gap(mesh, local.double().numpy()), dtype=torch.float32)
        gap = gap.reshape(2, -1)
        for f in range(2):
            deeper = gap[f][:, None] < gap[f][None, :] - GAP_TOLERANCE
            assert not (deeper & (load[f][:, None] < load[f][None, :])).any()
    env.close()


def _quat_matrix(q: torch.Tensor) -> torch.Tensor:
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    return quaternion_to_matrix(q)


def _rotation(links) -> torch.Tensor:
    return torch.stack([_quat_matrix(link.pose.q[0]) for link in links])


def test_quaternion_to_matrix_is_scipys_rotation_at_any_norm_and_batch_shape():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 7, 4)) * rng.uniform(0.1, 10, size=(5, 7, 1))  # w x y z, not unit
    ours = quaternion_to_matrix(torch.as_tensor(q)).numpy()
    reference = Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_matrix().reshape(5, 7, 3, 3)
    assert ours.shape == (5, 7, 3, 3)
    np.testing.assert_allclose(ours, reference, atol=1e-12)
    single = quaternion_to_matrix(torch.tensor([0.0, 0.0, 0.0, 2.0]))  # 180 degrees about z
    assert torch.equal(single, torch.diag(torch.tensor([-1.0, -1.0, 1.0])))
