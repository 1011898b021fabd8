"""Issue 14's "the task's behaviour unchanged where a default did not change": the same seeded
scripted-grasp episodes in this tree and in an earlier commit's (`--before REF`, default the commit
before the speed work), compared step by step.

This tree runs with the defaults that the speed work changed set back (`finger_collision='taxels'`,
no object hull budget); the two trees then simulate the same task. Per step it records the
robot's joint positions, the object's pose, the reward and the tactile reading (state
observations: the face budget of object visuals changes no physics). Each tree runs in a fresh
process; the trees must agree on every physics value to the bit. The tactile reading is compared
against the pad's force scale, since the taxel field is now computed in another order of float
operations (bench/results/2026-12-17-env_step.md: within 1.1e-5 of the net force).
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from env_step import BEFORE_REF, REPO, run_in, worktree

EPISODES, OBJECTS = 6, "train10"
# The defaults the speed work changed, set back in this tree (the before tree has no such options).
OLD_DEFAULTS = dict(finger_collision="taxels", object_max_hulls=None)


def record(out: Path, old_defaults: bool) -> None:
    """EPISODES scripted episodes, seeds 0.., in this process's tree -> out (npz)."""
    from maniskill_tactile.cpu_env import configure_env_process, make_cpu_env
    from maniskill_tactile.scripted import ScriptedGrasp

    configure_env_process()
    env = make_cpu_env(obs_mode="state", objects=(OBJECTS,), tactile="V", **(OLD_DEFAULTS if old_defaults else {}))
    base, rows = env.unwrapped, {"qpos": [], "object_pose": [], "reward": [], "tactile": []}
    for seed in range(EPISODES):
        env.reset(seed=seed)
        policy = ScriptedGrasp(base, seed=seed)
        policy.reset()
        done = False
        while not done:
            _, reward, terminated, truncated, _ = env.step(policy.act()[0].numpy())
            done = terminated or truncated
            rows["qpos"].append(base.agent.robot.get_qpos()[0].numpy())
            rows["object_pose"].append(base.obj.pose.raw_pose[0].numpy())
            rows["reward"].append(float(reward))
            rows["tactile"].append(base._memory["tactile"][0, -1].numpy())  # this step's reading
    env.close()
    np.savez(out, **{k: np.asarray(v) for k, v in rows.items()})


def record_in(tree: Path, out: Path, old_defaults: bool) -> dict[str, np.ndarray]:
    run_in(tree, __file__, "--record", str(out), *(["--old-defaults"] if old_defaults else []))
    return dict(np.load(out))


def main(before_ref: str) -> None:
    with tempfile.TemporaryDirectory() as folder, worktree(before_ref, Path(folder) / "before") as before:
        old = record_in(before, Path(folder) / "before.npz", old_defaults=False)
        new = record_in(REPO, Path(folder) / "after.npz", old_defaults=True)
    if len(old["reward"]) != len(new["reward"]):
        raise SystemExit(f"the episodes differ in length: {len(old['reward'])} steps before, {len(new['reward'])} after")
    differs = {key: float(np.abs(old[key] - new[key]).max()) for key in ("qpos", "object_pose", "reward")}
    force_scale = float(np.abs(old["tactile"]).max())
    tactile = float(np.abs(old["tactile"] - new["tactile"]).max())
    steps = len(old["reward"])
    print(f"{EPISODES} scripted episodes on {OBJECTS} (seeds 0-{EPISODES - 1}), {steps} steps, "
          f"before = {before_ref}, this tree with {OLD_DEFAULTS}:")
    for key, value in differs.items():
        print(f"  {key}: largest difference {value:.3g}{'  (the same to the bit)' if value == 0 else ''}")
    print(f"  tactile V: largest difference {tactile:.3g} N, {tactile / max(force_scale, 1e-12):.2g} of the largest "
          f"reading ({force_scale:.3g} N)")
    out = Path(__file__).parent / "results" / "same_trajectories.json"
    out.write_text(json.dumps(dict(before=before_ref, episodes=EPISODES, objects=OBJECTS, steps=steps,
                                   largest_difference=differs | {"tactile": tactile}, tactile_scale=force_scale),
                              indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE_REF, help="git ref of the earlier tree")
    parser.add_argument("--record", type=Path, help=argparse.SUPPRESS)  # internal: record in this tree
    parser.add_argument("--old-defaults", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.record:
        record(args.record, args.old_defaults)
    else:
        main(args.before)
