"""Errors a user can fix, reported as one clear line by the command-line entry points."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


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


def report_user_errors(fn: Callable[..., T]) -> Callable[..., T]:
    """Turn a :class:`PosegptError` into ``error: <message>`` on stderr and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as err:
            user_error = find_user_error(err)
            if user_error is None:
                raise
            print(f"error: {user_error}", file=sys.stderr)
            sys.exit(2)

    return wrapper
