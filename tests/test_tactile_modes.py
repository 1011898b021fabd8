"""Tactile modes: parsing, sizes, and what each mode reads from a per-taxel field."""

import pytest
import torch

from maniskill_tactile.robot.taxels import TAXEL_REGIONS, left_finger_taxels
from maniskill_tactile.tactile import TactileRange, TactileSpec, taxel_field

MODES = ["E", "B", "M", "V", "BK", "MK", "VK", "VK+V", "B+M"]


def test_fingertip_has_45_cuboids_and_5_spheres():
    kinds = [t.kind for t in left_finger_taxels()]
    assert kinds.count("box") == 45 and kinds.count("sphere") == 5


def test_taxel_layouts_follow_the_paper():
    inner = set(range(15))
    assert len(TAXEL_REGIONS[5]) == 5 and set(TAXEL_REGIONS[5]) <= inner  # centre line of the inner pad
    assert TAXEL_REGIONS[9][:5] == TAXEL_REGIONS[5] and all(15 <= i < 30 for i in TAXEL_REGIONS[9][5:])  # + back
    assert len(TAXEL_REGIONS[12]) == 12 and set(TAXEL_REGIONS[12]) <= inner


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("k", [5, 9, 12])
def test_mode_shape_and_dtype(mode, k):
    spec = TactileSpec.parse(mode, k)
    field = torch.randn(3, 2, 50, 3)
    out = spec.features(field)
    assert out.shape == (3, spec.dim) and out.dtype == torch.float32
    per_finger = {"E": 0, "B": 1, "M": 1, "V": 3, "BK": k, "MK": k, "VK": 3 * k}
    assert spec.dim == 2 * sum(per_finger[m] for m in mode.split("+"))


def test_modes_read_the_field():
    field = torch.zeros(1, 2, 50, 3)
    field[0, 0, 7] = torch.tensor([0.0, 3.0, 4.0])  # left finger, pad centre taxel: |f| = 5 N
    assert TactileSpec.parse("V").features(field).tolist() == [[0, 3, 4, 0, 0, 0]]
    assert TactileSpec.parse("M").features(field).tolist() == [[5, 0]]
    assert TactileSpec.parse("B").features(field).tolist() == [[1, 0]]
    mk = TactileSpec.parse("MK", 5).features(field)[0]
    assert mk[TAXEL_REGIONS[5].index(7)] == 5 and mk.sum() == 5


def test_field_splits_net_force_and_keeps_its_sum():
    force = torch.tensor([[[1.0, 2.0, 3.0], [0.0, -5.0, 0.0]]])
    weights = torch.zeros(1, 2, 50)
    weights[0, 0, :3] = torch.tensor([1.0, 1.0, 2.0])
    field = taxel_field(force, weights)
    assert torch.allclose(field[0, 0].sum(0), force[0, 0])
    assert torch.allclose(field[0, 0, 2], force[0, 0] / 2)
    assert field[0, 1].abs().sum() == 0  # contact nowhere near the skin is not sensed


@pytest.mark.parametrize("mode,k,message", [
    ("X", 12, "unknown tactile mode 'X'"),
    ("VK+Q", 12, "unknown tactile mode 'Q'"),
    ("E+V", 12, "cannot be combined"),
    ("VK", 7, "K=7 is not allowed; allowed: [5, 9, 12]"),
])
def test_bad_modes_are_named(mode, k, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]").replace("+", r"\+")):
        TactileSpec.parse(mode, k)


def _random_fields(seed: int) -> torch.Tensor:
    """Fields whose forces span 1e-3 to 1e4 N: within and far beyond the sensor's range."""
    generator = torch.Generator().manual_seed(seed)
    direction = torch.randn(64, 2, 50, 3, generator=generator)
    return direction * 10 ** (torch.rand(64, 2, 50, 1, generator=generator) * 7 - 3)


@pytest.mark.parametrize("sensor_range", [TactileRange(), TactileRange(pad=70.0, taxel=5.0), TactileRange(1.0, 1.0)])
@pytest.mark.parametrize("k", [5, 9, 12])
def test_readings_never_exceed_the_sensor_range(sensor_range, k):
    for seed in range(3):
        field = _random_fields(seed)
        spec = TactileSpec.parse("V+M+VK+MK", k, sensor_range)
        v, m, vk, mk = torch.split(spec.features(field), [6, 2, 6 * k, 2 * k], dim=1)
        assert v.reshape(-1, 2, 3).norm(dim=-1).max() <= sensor_range.pad * (1 + 1e-6)
        assert m.max() <= sensor_range.pad * (1 + 1e-6)
        assert vk.reshape(-1, 2 * k, 3).norm(dim=-1).max() <= sensor_range.taxel * (1 + 1e-6)
        assert mk.max() <= sensor_range.taxel * (1 + 1e-6)
        # within the range a reading is the force itself; beyond it, the force's direction at the limit
        pad = field.sum(dim=2)
        inside = pad.norm(dim=-1) <= sensor_range.pad
        assert torch.equal(v.reshape(-1, 2, 3)[inside], pad[inside])
        cosine = torch.nn.functional.cosine_similarity(v.reshape(-1, 2, 3)[~inside], pad[~inside], dim=-1)
        assert (cosine > 0.9999).all()
        taxels = field[:, :, TAXEL_REGIONS[k]]
        within = taxels.norm(dim=-1) <= sensor_range.taxel
        assert torch.equal(vk.reshape(-1, 2, k, 3)[within], taxels[within])


@pytest.mark.parametrize("pad,taxel", [(0.0, 25.0), (100.0, -1.0), (float("inf"), 25.0), (float("nan"), 1.0)])
def test_bad_sensor_ranges_are_named(pad, taxel):
    with pytest.raises(ValueError, match="tactile range (pad|taxel)=.* is not allowed; it must be a positive number"):
        TactileRange(pad, taxel)
