"""The MuJoCo model of the aerial manipulator, built with :class:`mujoco.MjSpec`.

World and body frames of the model are the z-up twins of NED/FRD (see aerial_interfaces.frames): world
NWU with its origin on the floor, body FLU at ``base_link`` (the URDF's base, the vehicle's
nominal centre of mass). The autopilot's local NED frame has its origin where the body rests at
the start (as PX4's EKF origin: z = 0 on the ground), i.e. GEAR_HEIGHT_M above the floor:
p_ned = (x, -y, GEAR_HEIGHT_M - z) of the model's (x, y, z).

Vehicle (paper, Table 3: 9 kg in total with batteries):

* body ``hexa``: 7.7 kg (frame, motors, 4 kg of batteries, computer), so 9.0 kg with the 1.3 kg of
  the two arms; inertia about its centre diag(0.30, 0.30, 0.52) kg m^2. Reasoning: six 0.25 kg
  motor/propeller units at 0.45 m give Izz ~ 0.30 and Ixx = Iyy ~ 0.15; the 4 kg battery pack
  (0.20 x 0.15 x 0.12 m) and the 2.2 kg central frame and electronics add ~ 0.05 to each axis;
  the six 0.1 kg carbon arms add ~ 0.10 / 0.05 / 0.05 (z / x / y); the landing gear adds the rest.
* six rotors in the hexa x configuration, numbered as PX4's SIH hexacopter, clockwise from m0 at
  front-right 30 deg: unit arm directions (x forward, y right) (0.866, 0.5), (0, 1),
  (-0.866, 0.5), (-0.866, -0.5), (0, -1), (0.866, -0.5), arm length ROTOR_ARM_M; m0, m2, m4 spin
  counter-clockwise seen from above, m1, m3, m5 clockwise. Rotor i produces thrust
  T_i = MAX_THRUST_N * w_i along body up and a drag torque KM_M * T_i about body down with sign
  +1 for m0, m2, m4 and -1 for m1, m3, m5 (FRD), where w_i is the motor state: a first-order lag
  of the command (MuJoCo ``filterexact`` actuator dynamics, tau MOTOR_TAU_S = 0.05 s as SIH).
* landing gear: four feet GEAR_HEIGHT_M below the body frame, with ground contact, so the arms in
  their take-off pose (shoulder roll +90 deg, horizontal, 0.15 m below the body frame) clear the
  ground.
* the dual arm from ``aerial_interfaces/urdf/dual_arm.urdf`` attached under the body (MuJoCo compiles the URDF;
  static links kept so ``left_ee`` / ``right_ee`` exist), each joint driven by a position
  actuator (servo: kp ARM_KP, kv ARM_KV, torque limit the URDF effort) following its target.
  Arm geoms collide with the floor only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from aerial_interfaces.arm_protocol import HOME_POSITION_RAD
from aerial_interfaces.description import dual_arm_urdf_path

__all__ = [
    "ARM_JOINTS",
    "ARM_HOME_POSITION_RAD",
    "ARM_PREFIX",
    "BODY_MASS_KG",
    "BODY_INERTIA_KG_M2",
    "GEAR_HEIGHT_M",
    "KM_M",
    "MAX_THRUST_N",
    "MOTOR_TAU_S",
    "ROTOR_ARM_M",
    "ROTOR_DIRECTIONS_FRD",
    "ROTOR_SPIN",
    "ModelInfo",
    "build_model",
]

BODY_MASS_KG = 7.7
BODY_INERTIA_KG_M2 = (0.30, 0.30, 0.52)
ROTOR_ARM_M = 0.45
ROTOR_HEIGHT_M = 0.05  # rotor plane above the body frame
MAX_THRUST_N = 30.0  # per rotor; thrust-to-weight 2.0 at 9 kg
KM_M = 0.02  # drag torque / thrust of a rotor [N m / N]
MOTOR_TAU_S = 0.05
GEAR_HEIGHT_M = 0.40
ARM_KP = 60.0  # servo stiffness [N m / rad]
ARM_KV = 3.0  # servo damping [N m s / rad]
ARM_ARMATURE = 0.01  # reflected rotor inertia of a servo [kg m^2]
ARM_PREFIX = "arm/"  # prefix of the URDF's names in the MuJoCo model ("arm/left_ee")

_S = math.sqrt(3.0) / 2.0
#: Unit arm directions of m0..m5 in the body FRD plane (x forward, y right), SIH numbering.
ROTOR_DIRECTIONS_FRD: tuple[tuple[float, float], ...] = (
    (_S, 0.5), (0.0, 1.0), (-_S, 0.5), (-_S, -0.5), (0.0, -1.0), (_S, -0.5),
)
#: Drag-torque sign about body z FRD (+1: counter-clockwise rotor seen from above).
ROTOR_SPIN: tuple[int, ...] = (1, -1, 1, -1, 1, -1)

#: Joint names of one arm in URDF order, per side.
ARM_JOINTS: dict[str, tuple[str, ...]] = {
    side: tuple(f"{side}_{j}" for j in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw",
                                         "elbow_pitch"))
    for side in ("left", "right")
}


def _arm_home() -> dict[str, tuple[float, ...]]:
    """Take-off / landing pose: shoulder roll +90 deg (arms sideways, section 6.2), the arm bus
    protocol's HOME_POSITION_RAD (aerial_interfaces/arm_protocol.py)."""
    return {side: tuple(float(v) for v in HOME_POSITION_RAD[side]) for side in ARM_JOINTS}


#: Arm joint positions the simulator starts in and holds with no emulator running [rad].
ARM_HOME_POSITION_RAD: dict[str, tuple[float, ...]] = _arm_home()


@dataclass(frozen=True)
class ModelInfo:
    """Indices into the compiled model, so the physics wrapper never looks names up per step."""

    body_id: int
    motor_actuators: tuple[int, ...]
    arm_actuators: dict[str, tuple[int, ...]]
    arm_qpos: dict[str, tuple[int, ...]]
    arm_dof: dict[str, tuple[int, ...]]
    ee_body: dict[str, int]
    total_mass_kg: float


def build_spec() -> mujoco.MjSpec:
    """The model as an editable MjSpec (not compiled)."""
    spec = mujoco.MjSpec()
    spec.modelname = "aerial_manipulator"
    spec.option.timestep = 0.001
    spec.option.gravity = [0.0, 0.0, -9.80665]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.fusestatic = False

    world = spec.worldbody
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50.0, 50.0, 0.1],
        contype=1, conaffinity=1, friction=[1.0, 0.005, 0.0001],
    )

    body = world.add_body(name="hexa", pos=[0.0, 0.0, GEAR_HEIGHT_M])
    body.add_freejoint(name="hexa_free")
    body.explicitinertial = True
    body.mass = BODY_MASS_KG
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = list(BODY_INERTIA_KG_M2)
    # Visual-only frame geometry (no mass: the inertial is explicit, no collision).
    body.add_geom(name="hub", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.12, 0.04, 0],
                  contype=0, conaffinity=0, mass=0.0)
    for i, (dx, dy) in enumerate(ROTOR_DIRECTIONS_FRD):
        x, y = ROTOR_ARM_M * dx, -ROTOR_ARM_M * dy  # FRD -> FLU
        body.add_geom(name=f"boom{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.012, 0, 0],
                      fromto=[0, 0, 0, x, y, ROTOR_HEIGHT_M], contype=0, conaffinity=0, mass=0.0)
        body.add_site(name=f"rotor{i}", pos=[x, y, ROTOR_HEIGHT_M],
                      type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.19, 0.005, 0])
    # Landing gear: four legs ending in feet on the ground.
    for i, (fx, fy) in enumerate(((0.22, 0.22), (0.22, -0.22), (-0.22, 0.22), (-0.22, -0.22))):
        body.add_geom(name=f"leg{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.01, 0, 0],
                      fromto=[fx * 0.5, fy * 0.5, -0.02, fx, fy, -GEAR_HEIGHT_M + 0.02],
                      contype=0, conaffinity=0, mass=0.0)
        body.add_geom(name=f"foot{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0],
                      pos=[fx, fy, -GEAR_HEIGHT_M + 0.02], contype=1, conaffinity=0,
                      mass=0.0, friction=[1.0, 0.005, 0.0001])

    for i, spin in enumerate(ROTOR_SPIN):
        act = spec.add_actuator(name=f"motor{i}", target=f"rotor{i}")
        act.trntype = mujoco.mjtTrn.mjTRN_SITE
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        act.dynprm[0] = MOTOR_TAU_S
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm[0] = 1.0
        act.biastype = mujoco.mjtBias.mjBIAS_NONE
        act.ctrllimited = True
        act.ctrlrange = [0.0, 1.0]
        # Force along site +z (body up) and drag torque: +spin about FRD z = -spin about FLU z.
        act.gear = [0.0, 0.0, MAX_THRUST_N, 0.0, 0.0, -spin * KM_M * MAX_THRUST_N]

    arm_spec = mujoco.MjSpec.from_file(str(dual_arm_urdf_path()))
    arm_spec.compiler.fusestatic = False
    for geom in arm_spec.geoms:  # the arms collide with the floor only
        geom.contype = 1
        geom.conaffinity = 0
    mount = body.add_frame(pos=[0.0, 0.0, 0.0])
    mount.attach_body(arm_spec.body("base_link"), ARM_PREFIX, "")

    for side, joints in ARM_JOINTS.items():
        for jname, q0 in zip(joints, ARM_HOME_POSITION_RAD[side], strict=True):
            joint = spec.joint(ARM_PREFIX + jname)
            joint.armature = ARM_ARMATURE
            lo, hi = joint.range
            act = spec.add_actuator(name=f"servo_{jname}", target=ARM_PREFIX + jname)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_position(kp=ARM_KP, kv=ARM_KV)
            act.ctrllimited = True
            act.ctrlrange = [lo, hi]
            act.forcelimited = True
            act.forcerange = [-3.0, 3.0]
            del q0
    return spec


def build_model() -> tuple[mujoco.MjModel, ModelInfo]:
    """Compile the model; returns it with the indices the simulator uses."""
    model = build_spec().compile()

    def aid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    def jid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, ARM_PREFIX + name)

    info = ModelInfo(
        body_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hexa"),
        motor_actuators=tuple(aid(f"motor{i}") for i in range(6)),
        arm_actuators={s: tuple(aid(f"servo_{j}") for j in js) for s, js in ARM_JOINTS.items()},
        arm_qpos={s: tuple(int(model.jnt_qposadr[jid(j)]) for j in js)
                  for s, js in ARM_JOINTS.items()},
        arm_dof={s: tuple(int(model.jnt_dofadr[jid(j)]) for j in js)
                 for s, js in ARM_JOINTS.items()},
        ee_body={s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{ARM_PREFIX}{s}_ee")
                 for s in ARM_JOINTS},
        total_mass_kg=float(sum(model.body_mass)),
    )
    return model, info
