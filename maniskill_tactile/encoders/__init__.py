"""Wrist-image encoder pretraining (`mstactile pretrain`) and the frozen encoder it produces.

    networks.py    conv (SAC-AE / DrQ) and ResNet-18 encoders, the decoder, input normalization
    data.py        collected LeRobot datasets -> frames with their targets (pose in the TCP frame, contact)
    augment.py     random shift and colour jitter
    objectives.py  reconstruction, privileged state, contrastive (ATC / CURL), tactile contact
    probes.py      linear probes of frozen features
    report.py      the probe table, PNG and Markdown report of a run
    checkpoint.py  the checkpoint folder; `load_encoder` -> FrozenEncoder
    pretrain.py    PretrainConfig and run_pretrain (the training loop)
"""

from maniskill_tactile.encoders.checkpoint import FrozenEncoder, load_encoder
from maniskill_tactile.encoders.pretrain import PretrainConfig, run_pretrain

__all__ = ["FrozenEncoder", "PretrainConfig", "load_encoder", "run_pretrain"]
