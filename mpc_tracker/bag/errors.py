# SPDX-License-Identifier: Apache-2.0
"""Errors of the bag package: callers catch :class:`BagError`, never ``Exception``."""

from __future__ import annotations


class BagError(Exception):
    """A bag that cannot be written, read or repaired; the message says why, in one line."""


class BagExistsError(BagError):
    """The bag path exists already; bags are never overwritten."""


class IncompleteBagError(BagError):
    """A bag whose recording did not finish (no summary or no metadata.yaml): repair it."""
