"""The snake as a Pinocchio model, for checking and benchmarking against a compiled peer.

Pinocchio (``pip install pin``) is a test and benchmark dependency only, so it
is imported when this function runs. The chain matches :mod:`.dynamics`:
prismatic x, prismatic y (massless), then one revolute z joint per link, link
frames at the tail-side joint, CM at (L/2, 0), no gravity (horizontal plane).
Vectors convert with :func:`.spatial.to_pinocchio` (Pinocchio is linear first).
"""
from __future__ import annotations

import numpy as np


def pinocchio_chain(model):
    """(pinocchio module, Model, Data) of a :class:`.model.SnakeModel`."""
    import pinocchio as pin

    pm = pin.Model()
    pm.gravity = pin.Motion.Zero()
    parent = 0
    joints = [pin.JointModelPX(), pin.JointModelPY()] + [pin.JointModelRZ() for _ in range(model.n_links)]
    for i, joint in enumerate(joints):
        offset = np.array([model.link_length if i >= 3 else 0.0, 0.0, 0.0])
        parent = pm.addJoint(parent, joint, pin.SE3(np.eye(3), offset), f'joint_{i}')
        if i >= 2:
            inertia = pin.Inertia(model.link_mass, np.array([model.link_length / 2.0, 0.0, 0.0]),
                                  np.diag([0.0, 0.0, model.link_inertia]))
            pm.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    return pin, pm, pm.createData()
