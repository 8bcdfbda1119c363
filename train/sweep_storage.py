"""Optuna storages of ``train.sweep``: an embedded journal file, or a database for many machines.

``open_storage(spec, ...)`` takes what ``--storage`` says:

* a path (the default, ``{run_dir}/optuna.journal``): Optuna's journal file storage,
  :class:`optuna.storages.JournalStorage` over
  :class:`~optuna.storages.journal.JournalFileBackend`. Every operation is appended to the file
  as one line under a file lock (a writer waits for it; a lock left by a killed process is broken
  after 30 s), and each process replays the log to its own copy of the study, so a waiting trial
  goes to exactly one of any number of local worker processes. SQLite was the other embedded
  choice. Optuna's database storage hands a waiting trial to one worker with a row lock
  (``SELECT ... FOR UPDATE``), which SQLite does not have, so two workers can take the same
  enqueued trial (optuna#4002: enqueued trials are not safe on SQLite in parallel); and a writer
  that waits past SQLite's busy timeout fails with ``database is locked``.
* a database URL (``postgresql://user@host/db``, also ``mysql://`` or ``sqlite:///``):
  :class:`optuna.storages.RDBStorage`, for workers on many machines. ``postgresql://`` is read
  as ``postgresql+psycopg://`` (psycopg 3, the ``sweep`` extra).

Both detect a killed worker by heartbeat: a running trial whose last heartbeat is older than
the grace period is failed by the next worker that looks, and
:class:`optuna.storages.RetryHeartbeatStaleTrialCallback` enqueues it again, with its user
attributes (the trial's folder, so the retry resumes its run). The database storage has this
built in. Optuna 5.1's journal storage has no heartbeat (optuna#6615 asks for it), so
:class:`HeartbeatJournalStorage` adds Optuna's heartbeat interface to it: the heartbeat is a
trial system attribute holding the time, written to the journal like any other.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna

# BaseHeartbeat is the interface of Optuna's heartbeat thread and fail_stale_trials; it is public
# only through this module
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.storages.journal import JournalFileBackend

from robotino_gym._optional import require

#: System attribute of a running trial holding its last heartbeat (Unix time [s]).
HEARTBEAT_ATTR = "sweep:heartbeat"
#: URL schemes read as a database (anything else is a journal file path).
DATABASE_SCHEMES = ("postgresql", "mysql", "sqlite")


def is_database(spec: str) -> bool:
    """Whether ``--storage`` names a database (a URL) rather than a journal file."""
    scheme = spec.split("://", 1)[0] if "://" in spec else ""
    return scheme.split("+", 1)[0] in DATABASE_SCHEMES


def database_url(url: str) -> str:
    """The SQLAlchemy URL of ``url``: plain ``postgresql://`` goes through psycopg 3."""
    if url.startswith("postgresql://"):
        return "postgresql+psycopg://" + url.removeprefix("postgresql://")
    return url


class HeartbeatJournalStorage(optuna.storages.JournalStorage, BaseHeartbeat):
    """Optuna's journal file storage with the heartbeat of its database storage.

    A running trial is stale once ``grace_period`` seconds have passed since its last
    heartbeat (or, before the first, since it started). The heartbeat's clock is the
    machine's: a journal file is for workers on one machine.
    """

    def __init__(
        self,
        path: str,
        heartbeat_interval: int,
        grace_period: int,
        stale_trial_callback: Callable | None = None,
    ) -> None:
        super().__init__(JournalFileBackend(path))
        self._heartbeat_interval = heartbeat_interval
        self._grace_period = grace_period
        self._stale_trial_callback = stale_trial_callback

    def record_heartbeat(self, trial_id: int) -> None:
        self.set_trial_system_attr(trial_id, HEARTBEAT_ATTR, time.time())

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        now = time.time()
        stale = []
        for trial in self.get_all_trials(
            study_id, deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)
        ):
            # a retried trial carries its predecessor's heartbeat: count from its start
            started = trial.datetime_start.timestamp() if trial.datetime_start else 0.0
            last = max(float(trial.system_attrs.get(HEARTBEAT_ATTR, 0.0)), started)
            if now - last > self._grace_period:
                stale.append(trial._trial_id)
        return stale

    def get_heartbeat_interval(self) -> int:
        return self._heartbeat_interval

    def get_heartbeat_stale_trial_callback(self) -> Callable | None:
        return self._stale_trial_callback


def open_storage(
    spec: str, heartbeat_interval: int, grace_period: int, max_retry: int
) -> optuna.storages.BaseStorage:
    """The Optuna storage ``spec`` names (see the module docstring), with heartbeats every
    ``heartbeat_interval`` s, stale trials failed after ``grace_period`` s and retried up to
    ``max_retry`` times."""
    if heartbeat_interval < 1 or grace_period <= heartbeat_interval:
        raise ValueError(
            "heartbeat_interval must be an int >= 1 [s] and grace_period larger than it, got "
            f"heartbeat_interval={heartbeat_interval!r}, grace_period={grace_period!r}"
        )
    if max_retry < 0:
        raise ValueError(f"max_retry must be an int >= 0, got {max_retry!r}")
    with warnings.catch_warnings():  # the heartbeat is experimental in Optuna 5
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        retry = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=max_retry)
        if is_database(spec):
            return _database_storage(spec, heartbeat_interval, grace_period, retry)
        Path(spec).parent.mkdir(parents=True, exist_ok=True)
        return HeartbeatJournalStorage(spec, heartbeat_interval, grace_period, retry)


def _database_storage(url: str, heartbeat_interval: int, grace_period: int, retry: Any) -> Any:
    sqlalchemy_exc = require("sqlalchemy.exc")
    if url.startswith("postgresql"):
        require("psycopg")
    for attempt in range(3):
        try:
            return optuna.storages.RDBStorage(
                database_url(url),
                engine_kwargs={"pool_pre_ping": True},
                heartbeat_interval=heartbeat_interval,
                grace_period=grace_period,
                heartbeat_stale_trial_callback=retry,
            )
        except (sqlalchemy_exc.IntegrityError, sqlalchemy_exc.ProgrammingError):
            # workers starting together on an empty database: another one created Optuna's
            # tables (or their types) between this one's check and its CREATE
            if attempt == 2:
                raise
            time.sleep(1.0)
    raise AssertionError("unreachable")
