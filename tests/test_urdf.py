"""The dual-arm URDF matches Table 2 of the paper."""

import math

import numpy as np
import pinocchio as pin

from aerial_interfaces.description import dual_arm_urdf_path

JOINTS = ["shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch"]
LIMITS_DEG = {"shoulder_pitch": (-90, 90), "shoulder_roll": (-30, 120), "shoulder_yaw": (-90, 90), "elbow_pitch": (-135, 135)}


def test_table2_geometry_limits_and_mass():
    model = pin.buildModelFromUrdf(str(dual_arm_urdf_path()))
    data = model.createData()
    assert model.nq == 8
    np.testing.assert_allclose(sum(i.mass for i in model.inertias), 1.3, rtol=1e-12)
    for side in ("left", "right"):
        for j in JOINTS:
            jid = model.getJointId(f"{side}_{j}")
            lo, hi = LIMITS_DEG[j]
            idx = model.joints[jid].idx_q
            np.testing.assert_allclose(
                [model.lowerPositionLimit[idx], model.upperPositionLimit[idx]],
                [math.radians(lo), math.radians(hi)], atol=1e-6)
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    pl = data.oMf[model.getFrameId("left_arm_base")].translation
    pr = data.oMf[model.getFrameId("right_arm_base")].translation
    np.testing.assert_allclose(np.linalg.norm(pl - pr), 0.30, atol=1e-12)  # 30 cm between shoulders
    ee = data.oMf[model.getFrameId("left_ee")].translation
    np.testing.assert_allclose(np.linalg.norm(ee - pl), 0.50, atol=1e-12)  # 25 + 25 cm
    # the end-effector z axis points out of the hand (down, at q = 0)
    np.testing.assert_allclose(data.oMf[model.getFrameId("left_ee")].rotation[:, 2], [0, 0, -1], atol=1e-6)
