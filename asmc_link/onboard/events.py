"""Autopilot events: what the vehicle has to tell the ground, with the severity it decided (MAV_SEVERITY), so the
GCS link sends them as STATUSTEXT without guessing a severity from the words."""

from __future__ import annotations

from typing import NamedTuple

from asmc_link.common.mavio import mavlink

CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
WARNING = mavlink.MAV_SEVERITY_WARNING
INFO = mavlink.MAV_SEVERITY_INFO


class Event(NamedTuple):
    """One STATUSTEXT's worth: MAV_SEVERITY and text."""

    severity: int
    text: str


def info(text: str) -> Event:
    return Event(INFO, text)


def warning(text: str) -> Event:
    return Event(WARNING, text)


def critical(text: str) -> Event:
    return Event(CRITICAL, text)
