"""The stable-baselines3 SAC reference, with separate actor and critic learning rates."""

from stable_baselines3 import SAC


class SB3SAC(SAC):
    """stable-baselines3's SAC with separate actor and critic learning rates (the reference).

    SB3's `_update_learning_rate` sets every optimizer to the one `learning_rate` schedule on each
    `train()` call; here the actor and critic optimizers get their own constant rates instead, and
    the entropy coefficient's keeps following `learning_rate`.
    """

    def __init__(self, *args, actor_learning_rate: float = 1e-4, critic_learning_rate: float = 1e-3, **kwargs):
        self.actor_learning_rate, self.critic_learning_rate = actor_learning_rate, critic_learning_rate
        super().__init__(*args, **kwargs)

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)  # logs SB3's rate; sets all of them to it
        for optimizer, lr in ((self.actor.optimizer, self.actor_learning_rate),
                              (self.critic.optimizer, self.critic_learning_rate)):
            for group in optimizer.param_groups:
                group["lr"] = lr
