"""Every numeric option of SAC and MPO refuses a value out of its range, naming its flag."""

import dataclasses
import math

import pytest

from maniskill_tactile.train.mpo import MPOConfig
from maniskill_tactile.train.sac import SACConfig

CONFIGS = {"sac": SACConfig, "mpo": MPOConfig}


def bad_values():
    """(flag prefix, option, value): -1 and non-finite values for every numeric option (any
    finite target entropy is allowed)."""
    for prefix, config in CONFIGS.items():
        for f in dataclasses.fields(config):
            if f.type in (int, float):
                yield from ((prefix, f.name, bad) for bad in (-1.0, math.nan, math.inf))
    yield from (("sac", "target_entropy", bad) for bad in (math.nan, -math.inf))


@pytest.mark.parametrize("prefix,name,bad", list(bad_values()))
def test_a_bad_value_names_its_flag(prefix, name, bad):
    with pytest.raises(ValueError, match=rf"^--{prefix}\.{name.replace('_', '-')}=.* is not allowed; it must be "):
        dataclasses.replace(CONFIGS[prefix](), **{name: bad}).check()


@pytest.mark.parametrize("config", list(CONFIGS.values()))
@pytest.mark.parametrize("hidden", [[], [0], [64, -1]])
def test_bad_layer_sizes_are_refused(config, hidden):
    with pytest.raises(ValueError, match=r"hidden=.* is not allowed; it must be one or more layer sizes >= 1"):
        dataclasses.replace(config(), hidden=hidden).check()


@pytest.mark.parametrize("config", list(CONFIGS.values()))
def test_defaults_pass(config):
    config().check()
