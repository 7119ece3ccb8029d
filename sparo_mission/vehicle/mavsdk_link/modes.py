"""Mode bookkeeping of the MAVSDK link: the vehicle's flight mode as its heartbeats show it, the
mode we last commanded, and whether a change was ours.

A change to a mode we did not command is the pilot, a GCS, or an autopilot failsafe: the executor
must then stop sending and never fight it (`external`). Pure: the link feeds it heartbeats' custom
modes and tells it what it commands.
"""
from __future__ import annotations

import collections

from sparo_mission.vehicle.mavlink_encoding import COPTER_MODES


class ModeTracker:
    def __init__(self, history: int = 50) -> None:
        self.custom_mode = -1                # -1: no heartbeat yet
        self.mode = "UNKNOWN"
        self.commanded: str | None = None
        self.external = False                # the mode changed to one we did not command
        self.external_changes = 0            # how many such changes were seen
        self._external_changes_at_command = 0
        self.history: collections.deque[tuple[float, str, bool]] = collections.deque(maxlen=history)

    @property
    def known(self) -> bool:
        return self.custom_mode != -1

    def command(self, mode: str) -> str | None:
        """Note `mode` as ours *before* sending it (the heartbeat showing it must not look external);
        returns the previous one for `command_failed`."""
        previous, self.commanded = self.commanded, mode
        self._external_changes_at_command = self.external_changes
        return previous

    def command_failed(self, previous: str | None) -> None:
        self.commanded = previous

    def took_over(self) -> None:
        """A mode we commanded was accepted (call it after the ACK): we have the vehicle again -
        unless someone else changed the mode after we sent ours (the pilot's LOITER over our
        BRAKE): then the vehicle is theirs, and stays so."""
        if self.external_changes == self._external_changes_at_command:
            self.external = False

    def refusal(self, armed: bool) -> str | None:
        """Why we must not command a mode now, or None. A flying vehicle whose mode someone else
        chose (pilot, GCS, an autopilot failsafe) is theirs: every command from our side - BRAKE,
        LAND, RTL, GUIDED - would fight them. On the ground (disarmed) nothing is taken from anyone."""
        if self.external and armed:
            return f"the vehicle is in {self.mode}, not by our command (pilot, GCS or an autopilot failsafe)"
        return None

    def observe(self, custom_mode: int, now_s: float) -> tuple[str, str, bool] | None:
        """A heartbeat's custom mode; (old, new, external) when it is a change, else None."""
        if custom_mode == self.custom_mode:
            return None
        old = self.mode
        new = COPTER_MODES.get(custom_mode, f"MODE_{custom_mode}")
        # The first mode we see is not a change; a change to a mode we did not command is external.
        external = self.custom_mode != -1 and new != self.commanded
        self.custom_mode, self.mode = custom_mode, new
        if external:
            self.external = True
            self.external_changes += 1
        self.history.append((now_s, new, external))
        return old, new, external
