"""Live status while a mission flies (drawing the executor's snapshot), and the one-shot
`sparo-mission status` text."""
from sparo_mission.status.view import StatusView, format_event, format_status, replay_log

__all__ = ["StatusView", "format_event", "format_status", "replay_log"]
