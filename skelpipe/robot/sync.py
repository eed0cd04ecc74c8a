"""Synchronisation onto the camera clock: clock checks, joint interpolation, a TF buffer, the report.

Times are int64 nanoseconds unless a name ends in ``_s``. Camera header stamps are the reference
clock. Joint states are linearly interpolated to a camera stamp when the two bracketing samples
are at most ``max_gap_ns`` apart; otherwise the frame is dropped with a reason. Buffers keep a
bounded time window, so memory does not grow with the recording.
"""

from __future__ import annotations

import bisect
from collections import Counter, deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera import invert_transform

NS = 1_000_000_000

# drop reasons (keys of SyncReport.dropped)
NO_JOINTS_BEFORE = "joint_state_not_yet_started"
NO_JOINTS_AFTER = "joint_state_ended"
JOINT_GAP = "joint_state_gap"
NON_FINITE = "non_finite_joints"
UNDECODABLE = "undecodable_image"
NO_TF = "no_camera_transform"
NO_ACTION = "no_action"
STALE_COMMAND = "stale_or_missing_command"


# ---- clocks ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClockChoice:
    """Which stamp a topic uses: "header" or "log", with the reason when it is "log"."""

    source: str
    reason: str = ""


def choose_clock(header_ns: Sequence[int], log_ns: Sequence[int], mode: str = "auto",
                 tolerance_s: float = 1.0) -> ClockChoice:
    """Decide the clock of a topic from its first few messages.

    Header stamps are used unless (auto mode) they are zero, go backwards, or their median offset
    from log time exceeds ``tolerance_s`` (simulation time, device uptime, unset clocks).
    """
    if mode in ("header", "log"):
        return ClockChoice(mode, "forced by config" if mode == "log" else "")
    h = np.asarray(header_ns, dtype=np.int64)
    l = np.asarray(log_ns, dtype=np.int64)
    if len(h) == 0:
        return ClockChoice("header")
    if (h == 0).any():
        return ClockChoice("log", "header stamps are zero")
    if len(h) > 1 and (np.diff(h) < 0).any():
        return ClockChoice("log", "header stamps go backwards")
    offset_s = float(np.median(np.abs(h - l))) / NS
    if offset_s > tolerance_s:
        return ClockChoice("log", f"header stamps are {offset_s:.3g} s away from log time "
                                  f"(another clock: simulation time or device uptime)")
    return ClockChoice("header")


def nominal_period_ns(stamps_ns: Sequence[int]) -> int:
    """Median positive spacing of a few stamps (ns); 0 if unknown."""
    d = np.diff(np.asarray(sorted(stamps_ns), dtype=np.int64))
    d = d[d > 0]
    return int(np.median(d)) if len(d) else 0


# ---- joint interpolation --------------------------------------------------------------------

def interpolate_bracketed(times_ns: np.ndarray, values: np.ndarray, query_ns: np.ndarray,
                          max_gap_ns: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Linear interpolation of samples to query times, only inside brackets <= ``max_gap_ns``.

    times_ns: (N,) sorted int64; values: (N, D); query_ns: (Q,).
    Returns ((Q, D) float64 values (NaN where not ok), (Q,) bool ok, Q reasons ("" when ok)).
    A query equal to a sample time takes that sample exactly.
    """
    times_ns = np.asarray(times_ns, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64).reshape(len(times_ns), -1)
    query_ns = np.asarray(query_ns, dtype=np.int64)
    out = np.full((len(query_ns), values.shape[1]), np.nan)
    ok = np.zeros(len(query_ns), dtype=bool)
    reasons = [""] * len(query_ns)
    if len(times_ns) == 0:
        return out, ok, [NO_JOINTS_BEFORE] * len(query_ns)
    hi = np.searchsorted(times_ns, query_ns, side="left")  # first sample >= query
    for i, (t, j) in enumerate(zip(query_ns, hi)):
        if j < len(times_ns) and times_ns[j] == t:
            out[i] = values[j]
        elif j == 0:
            reasons[i] = NO_JOINTS_BEFORE
            continue
        elif j == len(times_ns):
            reasons[i] = NO_JOINTS_AFTER
            continue
        else:
            t0, t1 = times_ns[j - 1], times_ns[j]
            if t1 - t0 > max_gap_ns:
                reasons[i] = JOINT_GAP
                continue
            w = (t - t0) / (t1 - t0)
            out[i] = (1.0 - w) * values[j - 1] + w * values[j]
        if not np.isfinite(out[i]).all():
            out[i] = np.nan
            reasons[i] = NON_FINITE
            continue
        ok[i] = True
    return out, ok, reasons


class SampleBuffer:
    """Time-ordered (t_ns, vector) samples of one stream, trimmed to a time window.

    Out-of-order samples (log order != stamp order) are inserted in place.
    """

    def __init__(self, width: int, keep_ns: int):
        self.width = width
        self.keep_ns = keep_ns
        self._t: list[int] = []
        self._v: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._t)

    def times_ns(self) -> np.ndarray:
        """(N,) int64 sample times currently held."""
        return np.asarray(self._t, dtype=np.int64)

    @property
    def latest_ns(self) -> int | None:
        return self._t[-1] if self._t else None

    def add(self, t_ns: int, value: np.ndarray) -> None:
        if self._t and t_ns < self._t[-1]:
            i = bisect.bisect_right(self._t, t_ns)
            self._t.insert(i, t_ns)
            self._v.insert(i, value)
        else:
            self._t.append(t_ns)
            self._v.append(value)

    def trim_before(self, t_ns: int) -> None:
        """Forget samples older than ``t_ns - keep_ns`` but keep one sample before it (the bracket)."""
        cut = bisect.bisect_left(self._t, t_ns - self.keep_ns) - 1
        if cut > 0:
            del self._t[:cut]
            del self._v[:cut]

    def interpolate(self, query_ns: np.ndarray, max_gap_ns: int):
        """See :func:`interpolate_bracketed`."""
        values = np.stack(self._v) if self._v else np.zeros((0, self.width))
        return interpolate_bracketed(np.asarray(self._t, dtype=np.int64), values, query_ns, max_gap_ns)

    def as_of(self, query_ns: int, max_age_ns: int) -> np.ndarray | None:
        """Latest sample at or before ``query_ns`` if not older than ``max_age_ns``, else None."""
        i = bisect.bisect_right(self._t, query_ns) - 1
        if i < 0 or query_ns - self._t[i] > max_age_ns:
            return None
        return self._v[i]

    def nearest_abs_dt_ns(self, query_ns: int) -> int | None:
        """|query - nearest sample time| in ns."""
        if not self._t:
            return None
        i = bisect.bisect_left(self._t, query_ns)
        cands = [abs(self._t[k] - query_ns) for k in (i - 1, i) if 0 <= k < len(self._t)]
        return min(cands)


# ---- TF -------------------------------------------------------------------------------------

class TfBuffer:
    """Transforms between frames: static (and zero-stamped) edges constant, dynamic ones
    interpolated (lerp translation, slerp rotation) between bracketing stamps.

    Edges are stored as ``T_parent_child`` (4, 4). Dynamic edges keep a window of ``keep_ns``.
    """

    def __init__(self, keep_ns: int = 10 * NS):
        self.keep_ns = keep_ns
        self.static: dict[tuple[str, str], np.ndarray] = {}
        self.dynamic: dict[tuple[str, str], deque] = {}
        self._parent_of: dict[str, str] = {}

    def add(self, parent: str, child: str, t_ns: int, T: np.ndarray, static: bool = False) -> None:
        parent, child = parent.lstrip("/"), child.lstrip("/")
        self._parent_of[child] = parent
        if static or t_ns == 0:
            self.static[(parent, child)] = np.asarray(T, dtype=np.float64)
            return
        q = self.dynamic.setdefault((parent, child), deque())
        q.append((t_ns, np.asarray(T, dtype=np.float64)))
        while len(q) > 2 and q[-1][0] - q[1][0] > self.keep_ns:
            q.popleft()

    def _edge(self, parent: str, child: str, t_ns: int) -> np.ndarray | None:
        if (parent, child) in self.static:
            return self.static[(parent, child)]
        q = self.dynamic.get((parent, child))
        if not q:
            return None
        times = [s[0] for s in q]
        j = bisect.bisect_left(times, t_ns)
        if j < len(times) and times[j] == t_ns:
            return q[j][1]
        if j == 0 or j == len(times):
            return None  # would extrapolate
        from scipy.spatial.transform import Rotation, Slerp  # only recordings with moving TF need it (0.3 s import)

        (t0, A), (t1, B) = q[j - 1], q[j]
        w = (t_ns - t0) / (t1 - t0)
        rots = Rotation.from_matrix(np.stack([A[:3, :3], B[:3, :3]]))
        T = np.eye(4)
        T[:3, :3] = Slerp([0.0, 1.0], rots)([w]).as_matrix()[0]
        T[:3, 3] = (1 - w) * A[:3, 3] + w * B[:3, 3]
        return T

    def frames(self) -> list[str]:
        """Every frame name the tree has seen (sorted)."""
        return sorted(set(self._parent_of) | set(self._parent_of.values()))

    def _chain_to_root(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent_of and len(chain) < 256:
            chain.append(self._parent_of[chain[-1]])
        return chain

    def lookup(self, target: str, source: str, t_ns: int) -> np.ndarray | None:
        """(4, 4) ``T_target_source`` at time ``t_ns``, or None if not connected / not bracketed."""
        target, source = target.lstrip("/"), source.lstrip("/")
        up_s = self._chain_to_root(source)
        up_t = self._chain_to_root(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            return None

        def to_ancestor(chain: list[str]) -> np.ndarray | None:
            T = np.eye(4)
            for child in chain[: chain.index(common)]:
                E = self._edge(self._parent_of[child], child, t_ns)
                if E is None:
                    return None
                T = E @ T
            return T

        T_common_source = to_ancestor(up_s)
        T_common_target = to_ancestor(up_t)
        if T_common_source is None or T_common_target is None:
            return None
        return invert_transform(T_common_target) @ T_common_source


# ---- report ---------------------------------------------------------------------------------

@dataclass
class SyncReport:
    """Per-episode synchronisation report (stored in the episode metadata, printed).

    largest_gap_s: widest joint-sample bracket met by a camera frame. p95_abs_dt_s: 95th percentile
    of |camera stamp - nearest joint sample|, seconds.
    """

    frames_seen: int = 0
    frames_kept: int = 0
    #: images missing from the camera's own sequence (stamp gaps of more than 1.5 nominal periods,
    #: counted in periods), before any were dropped here
    camera_frames_missing: int = 0
    #: observed actions: what happened to the last ``horizon`` frames ("drop" or "hold"), and how
    #: many frames got the held action of the last state
    last_frames: str = ""
    actions_held: int = 0
    dropped: Counter = field(default_factory=Counter)
    largest_gap_s: float = 0.0
    clocks: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    damaged: list[dict] = field(default_factory=list)  # integrity.Damage.to_json() per damaged region
    messages_unreadable: int = 0  # messages that did not deserialise (skipped)
    first_unreadable: str = field(default="", repr=False)
    _abs_dt_ns: list[int] = field(default_factory=list, repr=False)
    _last_camera_ns: int | None = field(default=None, repr=False)

    def note_camera_stamp(self, stamp_ns: int, period_ns: int) -> None:
        """Count the images a gap in the camera's stamps says are missing (period: nominal, ns)."""
        last = self._last_camera_ns
        if last is not None and period_ns > 0 and stamp_ns - last > 1.5 * period_ns:
            self.camera_frames_missing += int(round((stamp_ns - last) / period_ns)) - 1
        if last is None or stamp_ns > last:
            self._last_camera_ns = stamp_ns

    def drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] += n

    def note_dt(self, dt_ns: int | None) -> None:
        if dt_ns is not None:
            self._abs_dt_ns.append(int(dt_ns))

    def note_gap(self, gap_ns: int) -> None:
        self.largest_gap_s = max(self.largest_gap_s, gap_ns / NS)

    @property
    def p95_abs_dt_s(self) -> float:
        return float(np.percentile(self._abs_dt_ns, 95)) / NS if self._abs_dt_ns else 0.0

    def to_json(self) -> dict:
        return {"frames_seen": self.frames_seen, "frames_kept": self.frames_kept,
                "camera_frames_missing": self.camera_frames_missing,
                "last_frames": self.last_frames, "actions_held": self.actions_held,
                "frames_dropped": int(sum(self.dropped.values())), "dropped_by_reason": dict(self.dropped),
                "largest_joint_gap_s": self.largest_gap_s, "p95_abs_dt_s": self.p95_abs_dt_s,
                "clocks": dict(self.clocks), "warnings": list(self.warnings),
                "damaged": list(self.damaged), "messages_unreadable": self.messages_unreadable}

    def summary(self) -> str:
        drops = ", ".join(f"{k} {v}" for k, v in sorted(self.dropped.items())) or "none"
        missing = f"; {self.camera_frames_missing} missing from the camera's sequence" if self.camera_frames_missing else ""
        missing += f"; {self.actions_held} last frames hold the last state's action" if self.actions_held else ""
        return (f"{self.frames_kept}/{self.frames_seen} frames kept (dropped: {drops}{missing}); "
                f"largest joint gap {self.largest_gap_s * 1e3:.1f} ms; p95 |dt| {self.p95_abs_dt_s * 1e3:.2f} ms")


def merge_counts(counters: Iterable[Counter]) -> Counter:
    total: Counter = Counter()
    for c in counters:
        total.update(c)
    return total
