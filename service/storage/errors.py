"""The storage layer's errors, in a module of their own so that the reads and the writes (which
import each other's result types) both raise the same classes without importing each other."""

from __future__ import annotations


class StorageError(Exception):
    """Base class of the storage layer's errors."""


class JobNotFound(StorageError, LookupError):
    pass


class IllegalTransition(StorageError):
    """A pause/resume/cancel that the job's current status does not allow."""


class LeaseLost(StorageError):
    """The caller no longer owns the job's lease (expired and taken over, or released)."""
