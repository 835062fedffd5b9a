"""The flight policy (companion.control.flight) driven by a fake clock: every failsafe path, PX4's
offboard-loss Hold, a takeover, resume within 2 s and land after 2 s. No process, no sleep."""

from __future__ import annotations

import pytest

from companion.control.flight import (
    OFFBOARD_PAUSE_S,
    OWN_HOLD_WINDOW_S,
    Action,
    FlightPolicy,
    Resume,
    left_offboard_by_our_pause,
)
from companion.control.supervisor import Failsafe, Health

DT = 0.01
FAULTS = {
    Failsafe.LINK_LOST: Health(link_ok=False),
    Failsafe.MOCAP_LOST: Health(mocap_ok=False),
    Failsafe.ARMS_STALE: Health(arms_fresh=False),
    Failsafe.ARMS_DIVERGING: Health(arms_tracking=False),
    Failsafe.SAFETY_VIOLATION: Health(safety_ok=False),
    Failsafe.ESTIMATE_INVALID: Health(estimate_ok=False),
}


def flying() -> FlightPolicy:
    p = FlightPolicy()
    p.entered_offboard()
    return p


def run(p: FlightPolicy, t0: float, seconds: float, health: Health, mode: str | None = "OFFBOARD",
        phase: str = "execute", link_ok: bool = True, pause: float = 0.0):
    """Step the policy every 10 ms; return [(t, decision)]."""
    out = []
    n = int(round(seconds / DT))
    for k in range(n):
        t = t0 + k * DT
        out.append((t, p.step(t, health, phase=phase, mode=mode, link_ok=link_ok, stream_pause_s=pause)))
    return out


@pytest.mark.parametrize("fault", list(FAULTS), ids=lambda f: f.value)
def test_each_failsafe_holds_after_two_steps_and_resumes_within_two_seconds(fault: Failsafe) -> None:
    p = flying()
    assert all(d.action is Action.CONTINUE for _, d in run(p, 0.0, 1.0, Health()))
    link_ok = fault is not Failsafe.LINK_LOST
    bad = run(p, 1.0, 1.0, FAULTS[fault], link_ok=link_ok)
    # confirmed on the second consecutive step, raised once
    assert bad[0][1].action is Action.CONTINUE
    assert bad[1][1].action is Action.HOLD and bad[1][1].new_failsafes == (fault,)
    assert all(d.action is Action.HOLD and not d.new_failsafes for _, d in bad[2:])
    # PX4 holds (AUTO.LOITER) at our request; the fault clears after 1 s of hold: resume
    p.left_offboard()  # the loop's own AUTO.LOITER request
    p.vehicle_holding()
    if fault is Failsafe.ARMS_DIVERGING:  # latches: it never clears, the vehicle lands
        after = run(p, 2.0, 1.5, Health(), mode="AUTO.LOITER")
        assert [d.action for _, d in after].count(Action.LAND) > 0
        first_land = next(t for t, d in after if d.action is Action.LAND)
        assert first_land == pytest.approx(1.01 + 2.0)
        return
    t, d = run(p, 2.0, DT, Health(), mode="AUTO.LOITER")[0]
    assert d.action is Action.RESUME and d.resume is Resume.OFFBOARD_AGAIN
    p.entered_offboard()  # the loop took OFFBOARD back
    assert not p.in_hold and not p.holding_requested
    assert all(d.action is Action.CONTINUE for _, d in run(p, 2.01, 0.5, Health()))


@pytest.mark.parametrize("fault", [f for f in FAULTS if f is not Failsafe.ARMS_DIVERGING], ids=lambda f: f.value)
def test_a_failsafe_that_lasts_two_seconds_lands_and_stays_landing(fault: Failsafe) -> None:
    p = flying()
    out = run(p, 0.0, 3.0, FAULTS[fault], link_ok=fault is not Failsafe.LINK_LOST)
    actions = [d.action for _, d in out]
    first_hold = next(t for t, d in out if d.action is Action.HOLD)
    first_land = next(t for t, d in out if d.action is Action.LAND)
    assert first_hold == pytest.approx(0.01)
    assert first_land == pytest.approx(first_hold + 2.0)
    assert all(a is Action.HOLD for a in actions[1:actions.index(Action.LAND)])
    # final: even a healthy vehicle afterwards keeps landing
    assert all(d.action is Action.LAND for _, d in run(p, 3.0, 1.0, Health()))
    assert not p.in_offboard


def test_a_ground_station_hold_is_a_takeover() -> None:
    p = flying()
    d = p.step(0.0, Health(), phase="execute", mode="AUTO.LOITER", link_ok=True, stream_pause_s=0.0)
    assert d.action is Action.STAND_DOWN and d.mode == "AUTO.LOITER"
    assert not p.in_offboard
    # once stood down, a later mode is nobody's business of ours
    assert p.step(0.01, Health(), phase="execute", mode="POSCTL", link_ok=True).action is Action.CONTINUE


@pytest.mark.parametrize("mode", ["POSCTL", "AUTO.LAND", "AUTO.RTL", "ALTCTL", "MANUAL"])
def test_a_pilot_or_px4_failsafe_action_is_a_takeover_even_after_our_pause(mode: str) -> None:
    p = flying()
    d = p.step(0.0, Health(), phase="execute", mode=mode, link_ok=True, stream_pause_s=5.0)
    assert d.action is Action.STAND_DOWN and d.mode == mode


def test_px4_offboard_loss_hold_after_our_own_pause_is_taken_back() -> None:
    p = flying()
    d = p.step(0.0, Health(), phase="execute", mode="AUTO.LOITER", link_ok=True, stream_pause_s=1.4)
    assert d.action is Action.RETAKE_OFFBOARD
    assert left_offboard_by_our_pause("AUTO.LOITER", OFFBOARD_PAUSE_S)
    assert not left_offboard_by_our_pause("AUTO.LOITER", OFFBOARD_PAUSE_S - 0.01)


def test_px4_own_hold_during_a_link_loss_is_taken_back_when_the_link_returns() -> None:
    p = flying()
    run(p, 0.0, 1.0, Health(link_ok=False), mode="OFFBOARD", link_ok=False)
    # the link is back within 2 s; PX4 had fallen back to Hold by itself (we never asked)
    d = p.step(1.0, Health(), phase="execute", mode="AUTO.LOITER", link_ok=True)
    assert d.action is Action.RESUME and d.resume is Resume.OFFBOARD_AGAIN


def test_a_mode_found_when_the_hold_ends_is_a_takeover() -> None:
    p = flying()
    run(p, 0.0, 0.5, Health(mocap_ok=False))
    p.vehicle_holding()
    d = p.step(0.5, Health(), phase="execute", mode="POSCTL", link_ok=True)
    assert d.action is Action.STAND_DOWN and d.mode == "POSCTL"


def test_a_hold_during_take_off_resumes_with_the_take_off_again() -> None:
    p = FlightPolicy()  # not in OFFBOARD yet: PX4 flies AUTO.TAKEOFF
    run(p, 0.0, 0.5, Health(arms_fresh=False), mode="AUTO.TAKEOFF", phase="takeoff")
    p.vehicle_holding()
    d = p.step(0.5, Health(), phase="takeoff", mode="AUTO.LOITER", link_ok=True)
    assert d.action is Action.RESUME and d.resume is Resume.TAKEOFF_AGAIN


def test_no_takeover_is_judged_while_a_hold_is_on_or_the_link_is_down() -> None:
    p = flying()
    run(p, 0.0, 0.1, Health(mocap_ok=False))
    assert p.in_hold
    assert p.judge_mode("AUTO.LOITER", link_ok=True, stream_pause_s=0.0) is None
    q = flying()
    assert q.judge_mode("AUTO.LOITER", link_ok=False, stream_pause_s=0.0) is None
    assert q.judge_mode("OFFBOARD", link_ok=True, stream_pause_s=0.0) is None


def test_a_one_step_glitch_is_not_a_failsafe() -> None:
    p = flying()
    for k in range(100):  # every other step bad: never two in a row
        h = Health(mocap_ok=False) if k % 2 else Health()
        assert p.step(k * DT, h, phase="execute", mode="OFFBOARD", link_ok=True).action is Action.CONTINUE


def test_our_own_hold_taking_effect_after_the_fault_cleared_is_taken_back_not_a_takeover() -> None:
    """The hold request went out, the fault cleared before its heartbeat confirmed it (the vehicle
    still OFFBOARD: resume with nothing to do), then the request took effect: AUTO.LOITER within
    OWN_HOLD_WINDOW_S of asking is ours (OFFBOARD again); later it is a takeover."""
    p = flying()
    run(p, 0.0, 0.5, Health())
    held = run(p, 0.5, 0.05, Health(arms_fresh=False))
    assert held[-1][1].action is Action.HOLD
    p.asked_hold(0.55)
    d = run(p, 0.55, 0.01, Health(), mode="OFFBOARD")[-1][1]
    assert d.action is Action.RESUME and d.resume is Resume.NOTHING
    p.entered_offboard()  # the loop saw OFFBOARD still on
    late = p.step(0.55 + OWN_HOLD_WINDOW_S - 0.01, Health(), phase="execute", mode="AUTO.LOITER", link_ok=True)
    assert late.action is Action.RETAKE_OWN_HOLD
    p.entered_offboard()
    later = p.step(0.55 + OWN_HOLD_WINDOW_S + 0.5, Health(), phase="execute", mode="AUTO.LOITER", link_ok=True)
    assert later.action is Action.STAND_DOWN


def test_px4_hold_of_a_link_loss_seen_after_the_resume_is_taken_back() -> None:
    """A link loss holds; the link returns, the failsafe clears with the last heartbeat still
    OFFBOARD; the next heartbeat shows PX4's own offboard-loss Hold of that loss: ours to take
    back within OWN_HOLD_WINDOW_S, a takeover after it."""
    p = flying()
    run(p, 0.0, 0.5, Health())
    assert run(p, 0.5, 0.1, Health(link_ok=False), link_ok=False)[-1][1].action is Action.HOLD
    d = run(p, 0.6, 0.01, Health(), mode="OFFBOARD")[-1][1]
    assert d.action is Action.RESUME and d.resume is Resume.NOTHING
    p.entered_offboard()
    assert p.step(0.62, Health(), phase="execute", mode="AUTO.LOITER", link_ok=True).action is Action.RETAKE_OWN_HOLD
    p.entered_offboard()
    assert p.step(0.61 + OWN_HOLD_WINDOW_S + 0.1, Health(), phase="execute", mode="AUTO.LOITER",
                  link_ok=True).action is Action.STAND_DOWN
