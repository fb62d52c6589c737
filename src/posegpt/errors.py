"""Errors a user can fix, reported as one clear line by the command-line entry points."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from typing import NoReturn, TypeVar

from hydra.errors import CompactHydraException

T = TypeVar("T")
log = logging.getLogger(__name__)


class PosegptError(Exception):
    """Base of the errors caused by input (files, config values), not by bugs."""


class BadInputError(PosegptError, ValueError):
    """A dataset file or clip is unusable; the message names it and says why."""


class CheckpointError(PosegptError, ValueError):
    """A checkpoint path is missing, unreadable or not one of ours."""


class ConfigError(PosegptError, ValueError):
    """A config value is invalid; the message names the key."""


def find_user_error(err: BaseException) -> PosegptError | None:
    """The :class:`PosegptError` behind ``err``, following explicit ``raise ... from`` chains
    (Hydra's instantiate wraps what it raises that way); a bug raised while handling
    another error keeps its traceback."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, PosegptError):
            return err
        seen.add(id(err))
        err = err.__cause__
    return None


class JobFailed(CompactHydraException):
    """A job of a Hydra multirun stopped on a user error (already logged as ``error: ...``).

    An ordinary exception, so Hydra's launcher marks that job failed and runs the next
    one; at the end of the sweep Hydra prints its message alone (no traceback) and exits 1.
    """


def in_multirun() -> bool:
    """Whether this process runs a job of a Hydra ``-m`` sweep (MULTIRUN mode)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().get("mode") == RunMode.MULTIRUN


def exit_on(error: PosegptError) -> NoReturn:
    """Print ``error: <message>`` on stderr and exit with status 2."""
    print(f"error: {error}", file=sys.stderr)
    sys.exit(2)


def report_user_errors(fn: Callable[..., T]) -> Callable[..., T]:
    """Turn a :class:`PosegptError` into ``error: <message>`` on stderr and exit status 2.

    In a job of a ``-m`` sweep, exiting would end the whole sweep (Hydra's launcher only
    catches Exception): the message is logged (the console and the job's log file), then
    :class:`JobFailed` is raised, so only that job fails and the sweep goes on."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except JobFailed:  # reported by an inner entry point (the pipeline's eval step)
            raise
        except Exception as err:
            user_error = find_user_error(err)
            if user_error is None:
                raise
            if in_multirun():
                log.error("error: %s", user_error)
                raise JobFailed(f"error: {user_error}") from user_error
            exit_on(user_error)

    return wrapper
