"""Errors raised by the envelope study.

Exception hierarchy::

    EnvelopeError                  base of everything raised here
    ├── StudyError(ValueError)     a study description is malformed (unknown key, negative
    │                              trials, empty grid, negative wind, ...): raised while the
    │                              study is loaded, before any trajectory runs
    ├── ResultError(ValueError)    a result file cannot be read or lacks what a command needs
    └── ExecutionError(RuntimeError)  the executor failed (scheduler unreachable, a worker died)
        └── CheckpointError        an interrupted run's checkpoint cannot be used (another
                                   study or code, unreadable) or would be overwritten

Inside the batched engine failures are data, never exceptions: a trajectory that diverges,
aborts or times out gets an outcome code (:class:`envelope.engine.Outcome`), so one bad
sample never kills a chunk.
"""

from __future__ import annotations


class EnvelopeError(Exception):
    """Base class of envelope errors."""


class StudyError(EnvelopeError, ValueError):
    """A study description does not validate (the message names the field)."""


class ResultError(EnvelopeError, ValueError):
    """A result file is unreadable or lacks the variables a command needs."""


class ExecutionError(EnvelopeError, RuntimeError):
    """Running the study failed outside the simulated trajectories (scheduler, workers)."""


class CheckpointError(ExecutionError):
    """A checkpoint cannot be resumed (other study or code, unreadable) or is in the way."""
