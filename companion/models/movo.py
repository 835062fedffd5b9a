"""The Kinova Movo of section 7: holonomic base, prismatic torso, two 7-DOF Jaco2 arms.

State (eq. 53), n = 18::

    s = [p_V = (x, y, z_torso) m, theta rad, q_L (7) rad, q_R (7) rad]

The platform frame F_V ("base_link") is at (x, y, z_torso) with heading theta about the world z
axis: the paper's initial condition p_V = [0 0 0.2] is the torso at 0.2 m. The Pinocchio chain is
world -> prismatic x -> prismatic y -> prismatic z (torso) -> revolute z (theta) -> F_V, so
pinocchio's velocity coordinates are exactly zeta = ds/dt and the frame Jacobians need no
conversion. Agents: "base" (x, y, z_torso, theta: 4), "left_arm" (7), "right_arm" (7).

Jaco2 arms, 7 DOF, spherical wrist (Kinova j2s7s300). Classic Denavit-Hartenberg parameters from
Kinova's public documentation ("KINOVA Gen2 Ultra lightweight robot, user guide", DH table of the
7-DOF spherical-wrist arm; also used by the Kinova ROS stack), transform of link i:
T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with a_i = 0 and theta_i = q_i::

    i  alpha_i   d_i (m)
    1   pi/2    -D1           D1 = 0.2755 (base to shoulder)
    2   pi/2     0            D2 = D3 = 0.2050 (upper arm halves)
    3   pi/2    -(D2 + D3)    e2 = 0.0098 (elbow lateral offset)
    4   pi/2    -e2           D4 = 0.2073 (forearm)
    5   pi/2    -(D4 + D5)    D5 = D6 = 0.1038 (wrist segments)
    6   pi/2     0            D7 = 0.1600 (wrist to the centre of the hand)
    7   pi      -(D6 + D7)

DH frame 0 is the physical arm base frame rotated by pi about its x axis (so joint 2 sits D1 above
the base along the base's z axis). Joint limits, Kinova angle convention (= theta_i here): joints
1, 3, 5, 7 continuous; joint 2 in [47, 313] deg, joint 4 in [30, 330] deg, joint 6 in
[65, 295] deg. At q = (0, 180, 0, 180, 0, 180, 0) deg the arm stands straight along its base z
axis ("candle"), the hand D1 + D2 + D3 + D4 + D5 + D6 + D7 = 1.2604 m from the base.

Choices of this project (the paper does not give them): arm bases on the torso at
p^V = (0.1, +-0.15, 0.75) m, their z axes pointing sideways outward (left +y_V, right -y_V); the
torso stroke [0, 0.6] m. Link masses are approximate (Kinova's public description: 0.75, 0.85,
0.85, 0.68, 0.46, 0.46, 0.99 kg from shoulder to hand) at the link mid-points, used by the centre of
mass only. ``initial_state()`` is the paper's initial condition: platform at [0 0 0.2], left hand
at [0.66 0.15 0.85] m with orientation (w, x, y, z) = (0, -0.7071, 0.7071, 0), the right hand
0.40 m to its right with the same orientation (holding the 40 cm tray).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from companion.tpik.configuration import ArmInfo, RobotConfiguration

__all__ = ["MovoConfiguration", "JACO2_DH", "JACO2_LIMITS_DEG", "MOVO_ARM_MOUNTS"]

_D1, _D2, _D3, _D4, _D5, _D6, _D7, _E2 = (
    0.2755,
    0.2050,
    0.2050,
    0.2073,
    0.1038,
    0.1038,
    0.1600,
    0.0098,
)
#: (alpha_i rad, d_i m) of the seven Jaco2 links (classic DH, a_i = 0, theta_i = q_i).
JACO2_DH: tuple[tuple[float, float], ...] = (
    (math.pi / 2, -_D1),
    (math.pi / 2, 0.0),
    (math.pi / 2, -(_D2 + _D3)),
    (math.pi / 2, -_E2),
    (math.pi / 2, -(_D4 + _D5)),
    (math.pi / 2, 0.0),
    (math.pi, -(_D6 + _D7)),
)
#: Position limits (deg) of the seven joints; None: continuous.
JACO2_LIMITS_DEG: tuple[tuple[float, float] | None, ...] = (
    None,
    (47.0, 313.0),
    None,
    (30.0, 330.0),
    None,
    (65.0, 295.0),
    None,
)
_LINK_MASSES_KG = (0.7477, 0.8447, 0.8447, 0.6763, 0.463, 0.463, 0.99)
#: Arm base placements in F_V: (position m, rotation).
MOVO_ARM_MOUNTS = {
    "left": (np.array([0.1, 0.15, 0.75]), pin.utils.rpyToMatrix(-math.pi / 2, 0.0, 0.0)),
    "right": (np.array([0.1, -0.15, 0.75]), pin.utils.rpyToMatrix(math.pi / 2, 0.0, 0.0)),
}
_TORSO_RANGE_M = (0.0, 0.6)
# Initial joint angles (rad) solving the paper's initial condition (see initial_state()), found
# offline by damped least squares on this model; every joint >= 0.6 rad inside its limits.
_Q_LEFT_INIT = (
    0.557519291,
    4.851182284,
    2.424012118,
    4.077239637,
    -0.645124673,
    1.754507104,
    2.33839327,
)
_Q_RIGHT_INIT = (
    2.50058189,
    1.609568759,
    0.768343007,
    4.282790599,
    0.65686165,
    1.815574431,
    0.854411722,
)


def _rx(angle: float) -> NDArray[np.float64]:
    return pin.utils.rpyToMatrix(angle, 0.0, 0.0)


def build_movo_model() -> pin.Model:
    """The Pinocchio model of the Movo (base joints, torso, two Jaco2 arms from the DH table)."""
    model = pin.Model()
    model.name = "kinova_movo"
    eye = pin.SE3.Identity()
    jid = 0
    for name, joint in (
        ("base_x", pin.JointModelPX()),
        ("base_y", pin.JointModelPY()),
        ("torso_z", pin.JointModelPZ()),
        ("base_theta", pin.JointModelRZ()),
    ):
        jid = model.addJoint(jid, joint, eye, name)
        model.appendBodyToJoint(jid, pin.Inertia.Zero(), eye)
    vehicle_joint = jid
    base_fid = model.addFrame(pin.Frame("base_link", vehicle_joint, eye, pin.FrameType.BODY))
    inf = np.inf
    lower = [-inf, -inf, _TORSO_RANGE_M[0], -inf]
    upper = [inf, inf, _TORSO_RANGE_M[1], inf]
    for side in ("left", "right"):
        p_mount, r_mount = MOVO_ARM_MOUNTS[side]
        mount = pin.SE3(r_mount, p_mount)
        model.addFrame(
            pin.Frame(f"{side}_arm_base", vehicle_joint, base_fid, mount, pin.FrameType.OP_FRAME)
        )
        placement = mount * pin.SE3(_rx(math.pi), np.zeros(3))  # DH frame 0
        parent = vehicle_joint
        for i, (alpha, d) in enumerate(JACO2_DH):
            name = f"{side}_joint_{i + 1}"
            jid = model.addJoint(parent, pin.JointModelRZ(), placement, name)
            link = pin.SE3(_rx(alpha), np.array([0.0, 0.0, d]))
            com = np.array([0.0, 0.0, 0.5 * d])
            inertia = pin.Inertia.FromSphere(_LINK_MASSES_KG[i], 0.04)
            model.appendBodyToJoint(jid, pin.Inertia(inertia.mass, com, inertia.inertia), eye)
            model.addFrame(pin.Frame(f"{side}_link_{i + 1}", jid, eye, pin.FrameType.BODY))
            limit = JACO2_LIMITS_DEG[i]
            lower.append(-inf if limit is None else math.radians(limit[0]))
            upper.append(inf if limit is None else math.radians(limit[1]))
            placement = link
            parent = jid
        model.addFrame(pin.Frame(f"{side}_ee", parent, placement, pin.FrameType.OP_FRAME))
    model.lowerPositionLimit = np.array(lower)
    model.upperPositionLimit = np.array(upper)
    return model


class MovoConfiguration(RobotConfiguration):
    """Kinematics of the Kinova Movo at one state (one object per controller)."""

    vehicle_orientation_columns = (3,)

    def __init__(self) -> None:
        self.model = build_movo_model()
        self.n = 18
        self.agent_names = ("base", "left_arm", "right_arm")
        self.agent_sizes = (4, 7, 7)
        left = tuple(f"left_joint_{i}" for i in range(1, 8))
        right = tuple(f"right_joint_{i}" for i in range(1, 8))
        self.state_names = ("x", "y", "z_torso", "theta", *left, *right)
        self.controlled_indices = np.arange(18, dtype=np.intp)
        self.uncontrolled_indices = np.zeros(0, dtype=np.intp)
        self.vehicle_frame = "base_link"
        self.arms = {
            "left_arm": ArmInfo("left_arm", "left_arm_base", "left_ee", slice(4, 11), left),
            "right_arm": ArmInfo("right_arm", "right_arm_base", "right_ee", slice(11, 18), right),
        }
        self.state_lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.state_upper = np.array(self.model.upperPositionLimit, dtype=float)
        self._finish_init()
        self.vehicle_position = self._x_view[0:3]  # read-only view of the current state
        vj = self._vehicle_jacobian
        vj[0:3, 0:3] = np.eye(3)
        vj[5, 3] = 1.0
        self.vehicle_angular_map = np.array([[0.0], [0.0], [1.0]])
        self.update(self.initial_state())  # never expose an un-updated configuration

    _n_vehicle = 4

    def pinocchio_configuration(self) -> NDArray[np.float64]:
        return self._x.copy()

    def _to_pinocchio(self, x: NDArray[np.float64]) -> None:
        self._q_vehicle[4:] = x[4:]  # base joints stay at zero: kinematics in F_V
        theta = float(x[3])
        c, s = math.cos(theta), math.sin(theta)
        self.vehicle_rotation = np.array((c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)).reshape(3, 3)
        self.vehicle_euler = np.array((0.0, 0.0, theta))

    def _fill_zeta_map(self, c: NDArray[np.float64]) -> None:
        c[0:3, 0:3] = self.vehicle_rotation.T  # x, y, z columns are world axes

    def _vehicle_block(self) -> None:
        return None

    @staticmethod
    def initial_state() -> NDArray[np.float64]:
        """The paper's initial condition (section 7): platform at [0 0 0.2], holding the tray."""
        return np.array([0.0, 0.0, 0.2, 0.0, *_Q_LEFT_INIT, *_Q_RIGHT_INIT])
