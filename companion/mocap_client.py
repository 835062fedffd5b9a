"""Motion capture over Zenoh into the state estimator.

:class:`MocapClient` subscribes to ``{ns}/mocap/pose`` (docs/interfaces.md: ``seq``, ``stamp``,
``position_ned``, ``quaternion_wxyz``) on a session opened with :func:`aerial_interfaces.bus.open_session`,
stamps each sample's arrival on the companion's :class:`aerial_interfaces.bus.Clock`, and hands it to
:meth:`companion.estimation.StateEstimator.add_mocap_payload`, which validates it. Malformed
payloads are counted here (and in the estimator's stats), never raised on Zenoh's thread, and
per :class:`aerial_interfaces.bus.DropReason` in the process's intake counters (``drops``:
intakes ``mocap_pose``, and ``clock`` with ``feed_clock``).

With ``feed_clock=True`` the client also subscribes the clock to ``{ns}/clock`` (leave it False
when another part of the companion already does).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import zenoh

from aerial_interfaces.bus import (
    DEFAULT_NAMESPACE,
    PROCESS_INTAKE_DROPS,
    Clock,
    IntakeDrops,
    Keys,
    PayloadError,
    validate_namespace,
)
from companion.estimation import MocapSample, StateEstimator, parse_mocap_payload

__all__ = ["MocapClient"]


class MocapClient:
    """Feeds ``estimator`` from ``{namespace}/mocap/pose``; see the module docstring."""

    def __init__(
        self,
        session: zenoh.Session,
        estimator: StateEstimator,
        clock: Clock,
        *,
        namespace: str = DEFAULT_NAMESPACE,
        feed_clock: bool = False,
        on_sample: Callable[[int, float, float], None] | None = None,
        on_processed: Callable[[float], None] | None = None,
        pumped: bool = False,
        drops: IntakeDrops | None = None,
    ) -> None:
        self.keys = Keys(validate_namespace(namespace))
        self.drops = PROCESS_INTAKE_DROPS if drops is None else drops
        self.estimator = estimator
        self.clock = clock
        self._lock = threading.Lock()
        self.received = 0
        self.accepted = 0
        self.malformed = 0
        self.last_error: str | None = None
        self.last_seq: int | None = None
        #: the newest well-formed sample, as captured (what the companion forwards to the
        #: autopilot as vision: the sensor's sample, never the fused estimate)
        self.latest_sample: MocapSample | None = None
        #: called as ``on_sample(seq, arrival_monotonic_s, stamp_s)`` after each accepted sample (the
        #: control loop uses it to run right after a fresh sample: low mocap-to-setpoint latency)
        self._on_sample = on_sample
        #: called as ``on_processed(stamp_s)`` after each well-formed sample, fused or refused by
        #: the estimator (an outlier, out of order): what lockstep acknowledges (the intake has
        #: dealt with everything up to that stamp)
        self._on_processed = on_processed
        #: pumped: samples wait in a queue until the control loop's :meth:`pump` fuses them on its
        #: own thread, at its tick (the order of fusion then never depends on thread timing)
        self.pumped = bool(pumped)
        self._queue: deque[tuple[bytes, float]] = deque()
        self._arrived = threading.Condition(self._lock)
        self.pump_waits_expired = 0
        self._subs: list[Any] = [session.declare_subscriber(
            self.keys.mocap_pose, self._on_pose_queued if self.pumped else self._on_pose)]
        if feed_clock:
            self._subs.append(session.declare_subscriber(self.keys.clock, self._on_clock))

    def _on_pose_queued(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with self._arrived:
            self._queue.append((payload, time.monotonic()))
            self._arrived.notify_all()

    def wait_for_sample(self, timeout_s: float) -> bool:
        """Pumped mode: block up to ``timeout_s`` of wall time until a sample is queued."""
        with self._arrived:
            if not self._queue:
                self._arrived.wait(timeout_s)
            return bool(self._queue)

    def pump(self, until_seq: int | None = None, *, timeout_s: float = 1.0) -> int:
        """Pumped mode: fuse every queued sample, in arrival order, on the caller's thread; with
        ``until_seq`` (the simulator's newest mocap ``seq`` of a lockstep tick) wait until that
        sample has come (Zenoh delivers it: the wait is bounded by ``timeout_s`` of wall time
        only against a peer that died, counted in ``pump_waits_expired``). Returns the count."""
        n = 0
        deadline = None
        while True:
            with self._arrived:
                if not self._queue:
                    if until_seq is None or (self.last_seq is not None and self.last_seq >= until_seq):
                        return n
                    if deadline is None:
                        deadline = time.monotonic() + timeout_s
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        self.pump_waits_expired += 1
                        return n
                    self._arrived.wait(remaining)
                    continue
                payload, arrival = self._queue.popleft()
            self._process(payload, arrival)
            n += 1

    def _on_pose(self, sample: zenoh.Sample) -> None:
        self._process(sample.payload.to_bytes())

    def _process(self, payload: bytes, arrival: float | None = None) -> None:
        try:
            received_s = self.clock.now()
            try:
                parsed = parse_mocap_payload(payload, self.keys.mocap_pose)
            except PayloadError as exc:
                self.drops.drop("mocap_pose", exc)
                with self._lock:
                    self.received += 1
                    self.malformed += 1
                    self.last_error = str(exc)
                self.estimator.add_mocap_payload(payload, key=self.keys.mocap_pose, received_s=received_s)
                return
            arrival = time.monotonic() if arrival is None else arrival
            ok = self.estimator.add_mocap(parsed, received_s=received_s)
            with self._lock:
                self.received += 1
                self.accepted += int(ok)
                self.last_seq = parsed.seq if self.last_seq is None else max(self.last_seq, parsed.seq)
                if self.latest_sample is None or parsed.seq > self.latest_sample.seq:
                    self.latest_sample = parsed
            if ok and self._on_sample is not None:
                self._on_sample(parsed.seq, arrival, parsed.stamp)
            if self._on_processed is not None:
                self._on_processed(parsed.stamp)
        except Exception as exc:  # never raise on Zenoh's callback thread
            with self._lock:
                self.malformed += 1
                self.last_error = repr(exc)

    def _on_clock(self, sample: zenoh.Sample) -> None:
        try:
            self.clock.on_clock_sample(sample.payload.to_bytes(), self.keys.clock)
        except PayloadError as exc:
            self.drops.drop("clock", exc)

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs = []
