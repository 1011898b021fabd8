"""Finger contact forces, read from PhysX once per simulation step on both backends."""

from dataclasses import dataclass

import numpy as np
import sapien
import torch

from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.link import Link


@dataclass(frozen=True)
class FingerContacts:
    """Forces on the (left, right) finger links, world frame, each (N, 2, 3)."""

    net: torch.Tensor  # all contacts of the finger
    with_object: torch.Tensor
    with_table: torch.Tensor


def read_finger_contacts(scene, fingers: list[Link], obj: Actor, table: Actor) -> FingerContacts:
    if scene.gpu_sim_enabled:
        robot = fingers[0].articulation
        net = robot.get_net_contact_forces([f.name for f in fingers])
        with_object = torch.stack([scene.get_pairwise_contact_forces(f, obj) for f in fingers], dim=1)
        with_table = torch.stack([scene.get_pairwise_contact_forces(f, table) for f in fingers], dim=1)
        return FingerContacts(net, with_object, with_table)
    # CPU: one pass over PhysX's contact list instead of one query per pair, gathering the
    # points' impulses in Python lists and summing them in one numpy call (per-point numpy
    # arithmetic cost more than the walk). A point's impulse acts on bodies[0] of its contact.
    finger_bodies = [f._objs[0] for f in fingers]
    obj_body, table_body = _rigid_body(obj), _rigid_body(table)
    impulses, rows = [], []  # rows: (finger, sign, other: 0 object, 1 table, 2 anything else)
    for contact in scene.px.get_contacts():
        bodies = contact.bodies
        for side in (0, 1):
            if bodies[side] is finger_bodies[0] or bodies[side] is finger_bodies[1]:
                other = bodies[1 - side]
                row = (int(bodies[side] is finger_bodies[1]), 1.0 - 2.0 * side,
                       0 if other is obj_body else 1 if other is table_body else 2)
                for point in contact.points:
                    impulses.append(point.impulse)
                    rows.append(row)
    forces = np.zeros((3, 2, 3))  # net, with object, with table
    if impulses:
        finger, sign, other = np.asarray(rows).T
        impulse = np.asarray(impulses) * sign[:, None]
        finger = finger.astype(int)
        np.add.at(forces[0], finger, impulse)
        for kind in (0, 1):
            np.add.at(forces[1 + kind], finger[other == kind], impulse[other == kind])
    forces = torch.as_tensor(forces / scene.timestep, dtype=torch.float32)[:, None]
    return FingerContacts(forces[0], forces[1], forces[2])


def _rigid_body(actor: Actor):
    """The PhysX body of a single-scene actor (what a contact's `bodies` holds)."""
    return actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
