"""Errors that are the user's to fix (bad parameters, missing files): shown as one line."""
from __future__ import annotations

from .params import ParameterError


class RailmrUserError(RuntimeError):
    """An expected failure the user can fix (unknown controller, missing model file, ...)."""


_USER_ERRORS: list[type[BaseException]] = [ParameterError, RailmrUserError, FileNotFoundError]


def register_user_error(cls: type[BaseException]) -> type[BaseException]:
    """Mark an exception class as a user error (CLI prints it as one line, exits 2)."""
    _USER_ERRORS.append(cls)
    return cls


def is_user_error(exc: BaseException) -> bool:
    return isinstance(exc, tuple(_USER_ERRORS))
