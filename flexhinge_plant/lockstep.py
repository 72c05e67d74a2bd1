"""Lockstep bookkeeping of the plant: which commands for the current step are in, which are lost.

Pure Python, no rclpy: the plant node feeds it commands and wall-clock times and asks whether the
step may advance.  A channel whose command does not arrive within the timeout is declared lost
(the watchdog): its actuator is zeroed and the loop goes on without it, until a command for the
current step arrives from it again.  Only the time the plant itself was running counts: a plant
process starved by its host (its watchdog checks far apart) does not blame the channels whose
commands wait, unread, in its queue.

A channel is armed (timed) only by an answer given while it is required.  A participant that
joins (an identification adding ``excitation``, a recorder adding ``recorder``) gets the longer
`LockstepGate.join_timeout_s` for its first answer: that answer may wait in a reliable reader
behind a sample the transport dropped while the plant ran free, until the writer's next
heartbeat repairs it (Fast DDS: every 3 s by default), far longer than the command timeout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

CHANNELS = ("torque", "force", "v1a", "v2a", "excitation", "recorder")
#: channels of participants that join and leave the lockstep (identification, recorder): one
#: that goes silent is dropped from ``required_commands``, not zeroed
PARTICIPANTS = ("excitation", "recorder")


@dataclass
class GateEvent:
    """A change of a channel's health, for diagnostics."""

    channel: str
    lost: bool
    step: int
    #: plant running time the channel had been silent when declared lost (0 when it came back)
    silent_s: float = 0.0
    #: answers it gave meanwhile stamped for another step, and the last such stamp
    off_step: tuple[int, int] = (0, 0)


@dataclass
class LockstepGate:
    """Decides when step ``k`` may advance.

    Parameters
    ----------
    required : tuple of str
        Channels the plant waits for (subset of `CHANNELS`).
    timeout_s : float
        Wall-clock time a required channel may be silent at one step before it is declared lost.
    stall_after_s : float, optional
        A gap longer than this between two `expire` checks (which the plant runs periodically)
        means the plant itself was not running; the gap is not counted as silence.  ``None``:
        every second counts.
    join_timeout_s : float, optional
        Plant running time a participant (`PARTICIPANTS`) that has just been required may take
        for its first answer before it is declared lost.  ``None``: it is waited for without a
        timeout, like every other channel that has not answered yet.

    Notes
    -----
    Call `open_step` when sample ``k`` has been published, `record` for each command that comes in
    and `expire` periodically; `ready` tells when every live channel has answered step ``k``.
    `required` may be changed between steps (e.g. to add the identification excitation).
    """

    required: tuple[str, ...]
    timeout_s: float
    stall_after_s: float | None = None
    join_timeout_s: float | None = None
    step: int = 0
    values: dict[str, float | tuple[float, ...]] = field(default_factory=dict)
    lost: set[str] = field(default_factory=set)
    armed: set[str] = field(default_factory=set)
    #: channel -> (answers stamped for another step since the current one opened, the last stamp)
    off_step: dict[str, tuple[int, int]] = field(default_factory=dict)
    _answered: set[str] = field(default_factory=set)
    _opened_at_s: float = 0.0
    _checked_at_s: float | None = None
    _joining_s: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = set(self.required) - set(CHANNELS)
        if unknown:
            raise ValueError(
                f"required_commands: unknown channel(s) {sorted(unknown)}; allowed: {CHANNELS}"
            )
        if not self.timeout_s > 0:
            raise ValueError(f"command_timeout_s must be > 0, got {self.timeout_s}")

    def require(self, required: tuple[str, ...]) -> None:
        """Change the channels waited for; a channel no longer required is forgotten.

        Forgotten means: no longer lost (its diagnostic clears), no longer armed (when it is
        required again, e.g. by the next identification run, the plant waits for its first
        answer as at start-up, a participant up to `join_timeout_s`), no value held.
        """
        for channel in set(self.required) - set(required):
            self.lost.discard(channel)
            self.armed.discard(channel)
            self.values.pop(channel, None)
            self._joining_s.pop(channel, None)
        self.required = tuple(required)

    def open_step(self, step: int, now_s: float) -> None:
        """Start waiting for the commands that answer sample ``step``."""
        self.step = step
        self._answered.clear()
        self._opened_at_s = now_s
        if self.off_step:
            self.off_step.clear()

    def record(self, channel: str, step: int, value: float | tuple[float, ...]) -> GateEvent | None:
        """Take a command stamped for ``step``; stale or future ones are ignored.

        Returns a `GateEvent` when a lost channel comes back.  An answer for another step is
        counted in `off_step` (a channel that answers, but late or early, is not silent: the
        diagnostic of a lost channel says so).
        """
        if step != self.step:
            count, _ = self.off_step.get(channel, (0, 0))
            self.off_step[channel] = (count + 1, step)
            return None
        self.values[channel] = value
        self._answered.add(channel)
        if channel not in self.armed and channel in self.required:
            # the first answer while required arms it (an answer nobody waited for does not)
            self.armed.add(channel)
            self._joining_s.pop(channel, None)
        if channel in self.lost:
            self.lost.discard(channel)
            return GateEvent(channel, lost=False, step=step)
        return None

    def ready(self) -> bool:
        """Whether every required, live channel has answered the current step."""
        answered, lost = self._answered, self.lost
        for c in self.required:  # a plain loop: this runs for every command that comes in
            if c not in answered and c not in lost:
                return False
        return True

    def waiting_for(self) -> list[str]:
        """Required, live channels that have not answered the current step yet."""
        return [c for c in self.required if c not in self._answered and c not in self.lost]

    def waited_s(self, now_s: float) -> float:
        """Wall-clock time since the current step was opened."""
        return now_s - self._opened_at_s

    def expire(self, now_s: float) -> list[GateEvent]:
        """Declare lost every armed channel silent for longer than the timeout at this step.

        A channel is armed once it has answered a step while required: until then the plant
        waits for it without a timeout (the graph is still coming up), or, for a participant
        that joins, for up to `join_timeout_s`.  A gap of more than `stall_after_s` since the
        previous check is the plant's own stall and is not counted.
        """
        stall_s = self.stall_after_s
        since_s = None if self._checked_at_s is None else now_s - self._checked_at_s
        stalled = stall_s is not None and since_s is not None and since_s > stall_s
        if stalled:
            # the plant was not running in between: that stretch is nobody's silence
            stalled_s = now_s - max(self._checked_at_s, self._opened_at_s)
            self._opened_at_s += max(stalled_s, 0.0)
        self._checked_at_s = now_s
        events = self._expire_joining(0.0 if stalled or since_s is None else since_s)
        silent_s = now_s - self._opened_at_s
        if silent_s < self.timeout_s:
            return events
        for channel in self.waiting_for():
            if channel not in self.armed:
                continue
            self.values.pop(channel, None)
            events.append(self._lose(channel, silent_s))
        return events

    def _expire_joining(self, running_s: float) -> list[GateEvent]:
        """Count ``running_s`` against the participants waited for since they joined."""
        if self.join_timeout_s is None:
            return []
        events = []
        for channel in self.waiting_for():
            if channel in self.armed or channel not in PARTICIPANTS:
                continue
            waited_s = self._joining_s.get(channel, 0.0) + running_s
            self._joining_s[channel] = waited_s
            if waited_s > self.join_timeout_s:
                del self._joining_s[channel]
                events.append(self._lose(channel, waited_s))
        return events

    def _lose(self, channel: str, silent_s: float) -> GateEvent:
        """Declare ``channel`` lost at this step; its event says what it sent meanwhile."""
        self.lost.add(channel)
        return GateEvent(channel, True, self.step, silent_s, self.off_step.get(channel, (0, 0)))

    def value(self, channel: str, default: float | tuple[float, ...] = 0.0):
        """The command to apply for a channel: its value, or ``default`` if lost or never seen."""
        if channel in self.lost:
            return default
        return self.values.get(channel, default)
