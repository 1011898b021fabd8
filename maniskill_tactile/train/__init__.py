"""The training stage: off-policy RL (SAC, MPO) on TactileGrasp-v1 with a frozen image encoder."""
