"""Ending asyncio tasks: one way to cancel a task and be sure it has stopped.

Whoever cancels a task has taken over its job (the streamer stops, a phase is left, the link
closes), so the task's own end is not news: a cancellation is expected, and an error the task
ended with is logged here instead of being raised into the code that is shutting down.
"""
from __future__ import annotations

import asyncio
import logging

_log = logging.getLogger(__name__)


async def cancel_and_wait(*tasks: asyncio.Task | None) -> None:
    """Cancel every task still running, then wait until each has really ended. None entries and
    the calling task itself (which cannot wait for its own end) are skipped."""
    current = asyncio.current_task()
    pending = [t for t in tasks if t is not None and t is not current]
    for task in pending:
        task.cancel()
    for task in pending:
        try:
            await task
        except asyncio.CancelledError:
            pass
        except Exception:  # noqa: BLE001 - see the module doc
            _log.exception("task %s ended with an error", task.get_name())
