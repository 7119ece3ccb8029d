"""Live status while a mission flies, and the one-shot `sparo-mission status` text."""
from sparo_mission.status.feed import executor_snapshot, feed
from sparo_mission.status.view import SNAPSHOT_KEYS, StatusView, format_event, format_status, replay_log

__all__ = ["SNAPSHOT_KEYS", "StatusView", "executor_snapshot", "feed", "format_event", "format_status",
           "replay_log"]
