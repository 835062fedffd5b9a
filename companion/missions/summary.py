"""The summary ``companion mission check`` prints of a valid mission: platform, rates, tasks by
priority with their role and cooperation (Table 1 of the paper unless the file sets a priority),
phases and trajectories."""

from __future__ import annotations

from companion.missions import schema as S

__all__ = ["summarize"]


def summarize(mission: S.Mission) -> list[str]:
    """Human-readable summary lines: platform, tasks (role, cooperation, priority), phases."""
    from companion.missions.schema import task_cooperation, task_priority, task_role

    out = [f"mission {mission.name}: platform {mission.platform}"]
    if mission.description:
        out.append(f"  {mission.description.strip().splitlines()[0]}")
    if mission.platform == "aerial_dual_arm":
        out.append(
            f"  rates: control {mission.rates.control_hz:g} Hz, setpoints {mission.rates.setpoint_hz:g} Hz; "
            f"mavlink {mission.connection.mavlink_url}, namespace {mission.connection.namespace}"
        )
    else:
        out.append(f"  rates: control {mission.rates.control_hz:g} Hz (in-process kinematic simulation)")
    out.append(f"  tasks ({len(mission.tasks)}), by priority (role, cooperation; * priority set in the file, else Table 1):")
    for t in mission.hierarchy():
        prio = f"{task_priority(t, mission.trajectories)}{'*' if t.priority is not None else ' '}"
        out.append(
            f"    {prio:>3}  {t.name:<28} {t.type:<17} "
            f"{task_role(t).name.lower():<12} {task_cooperation(t, mission.trajectories).name.lower()}"
        )
    out.append("  phases:")
    total = 0.0
    for i, p in enumerate(mission.phases):
        if p.type == "takeoff":
            detail = f"to {p.altitude_m:g} m"
        elif p.type == "move_to_start":
            detail = f"to NED {p.position_ned} yaw {p.yaw_deg:g} deg at <= {p.max_speed_m_s:g} m/s"
        elif p.type in ("execute", "hold"):
            detail = f"{p.duration_s:g} s"
            total += p.duration_s
        else:
            detail = ""
        out.append(f"    {i}  {p.type:<14} {detail}")
    out.append(f"  timed phases: {total:g} s")
    if mission.trajectories:
        out.append("  trajectories: " + ", ".join(
            f"{n} ({t.type}, {t.frame}{', relative' if t.relative else ''})" for n, t in mission.trajectories.items()))
    return out
