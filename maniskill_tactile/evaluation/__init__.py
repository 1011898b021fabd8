"""The evaluation stage (`mstactile evaluate`): a policy's grasp success on seen and held-out
object sets, with confidence intervals, report files, plots and rollout videos."""

from maniskill_tactile.evaluation.run import EvaluateConfig, run_evaluate

__all__ = ["EvaluateConfig", "run_evaluate"]
