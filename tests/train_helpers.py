"""What the training-stage tests share: batches, a checkpoint round trip, one torch thread."""

import io

import pytest
import torch

from maniskill_tactile.train.agent import Batch


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Small networks run faster on one thread, and far faster on a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def random_batch(obs_dim=4, action_dim=2, size=64, seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.randn(size, obs_dim, generator=g), torch.rand(size, action_dim, generator=g) * 2 - 1,
                 torch.randn(size, generator=g), torch.randn(size, obs_dim, generator=g), torch.full((size,), 0.99))


def saved_and_loaded(state: dict) -> dict:
    """Through torch.save, as a checkpoint goes (an optimizer's state dict shares its tensors otherwise)."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    return torch.load(buffer, weights_only=False)
