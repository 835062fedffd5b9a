"""Land detector: PX4's MulticopterLandDetector, simplified.

PX4 (``src/modules/land_detector/MulticopterLandDetector.cpp``) decides in three stages, each
held for a while before it counts:

* ground contact: no vertical motion (|vz| < LNDMC_Z_VEL_MAX), no horizontal motion
  (< LNDMC_XY_VEL_MAX), and a descent commanded or thrust below 0.6 hover; held 0.35 s;
* maybe landed: ground contact with thrust at most MPC_THR_MIN + 0.3 (MPC_THR_HOVER -
  MPC_THR_MIN); held 0.25 s;
* landed: maybe landed for LNDMC_TRIG_TIME in all.

Take-off is detected at once, when thrust leaves idle or |vz| > 0.5 m/s. Disarmed, the vehicle is
landed.
"""

from __future__ import annotations

import math

from vehicle_sim.commander.interface import VehicleState
from vehicle_sim.params import ParamStore

__all__ = ["LandDetector"]

_GROUND_CONTACT_HOLD_S = 0.35
_MAYBE_LANDED_HOLD_S = 0.25


class LandDetector:
    """The three land-detector stages of the module docstring, updated at 50 Hz.

    Attributes:
        landed, maybe_landed, ground_contact: the stages (all True disarmed).
        landed_since_s: sim time [s] the vehicle was last detected landed (or disarmed, or armed:
            the commander resets it at arming, the start of the auto-disarm timeouts).
    """

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.landed = True
        self.maybe_landed = True
        self.ground_contact = True
        self.landed_since_s = 0.0
        self._gc_since: float | None = None
        self._ml_since: float | None = None

    def update(self, st: VehicleState, *, armed: bool, descent_commanded: bool) -> bool:
        """Advance the detector to st; True when the vehicle has just been detected landed."""
        p = self.params
        now = st.time_s
        if not armed:
            self.landed = self.maybe_landed = self.ground_contact = True
            self._gc_since = self._ml_since = None
            self.landed_since_s = now
            return False
        vx, vy, vz = st.velocity_ned
        hover = p.get("MPC_THR_HOVER")
        thr_min = p.get("MPC_THR_MIN")
        low_thrust = st.thrust <= thr_min + (hover - thr_min) * 0.3
        still = abs(vz) < p.get("LNDMC_Z_VEL_MAX") and math.hypot(vx, vy) < p.get(
            "LNDMC_XY_VEL_MAX")
        gc = still and (descent_commanded or st.thrust < 0.6 * hover)
        self._gc_since = (self._gc_since if self._gc_since is not None else now) if gc else None
        self.ground_contact = gc and now - self._gc_since >= _GROUND_CONTACT_HOLD_S
        ml = self.ground_contact and low_thrust
        self._ml_since = (self._ml_since if self._ml_since is not None else now) if ml else None
        self.maybe_landed = ml and now - self._ml_since >= _MAYBE_LANDED_HOLD_S
        was = self.landed
        if self.landed:
            # take-off detected as soon as thrust leaves idle (PX4: not maybe-landed any more)
            self.landed = not (st.thrust > thr_min + (hover - thr_min) * 0.3 or abs(vz) > 0.5)
        else:
            self.landed = self.maybe_landed and now - self._ml_since >= p.get(
                "LNDMC_TRIG_TIME") - _MAYBE_LANDED_HOLD_S
        if self.landed and not was:
            self.landed_since_s = now
            return True
        if was and not self.landed:
            self._gc_since = self._ml_since = None
            self.maybe_landed = self.ground_contact = False
        return False
