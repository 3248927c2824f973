"""Road profile: the peak adhesion under the tyre, changing with time or with distance."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class RoadSegment:
    """Peak adhesion ``mu_peak`` on [start, end), in seconds or metres as the profile says."""

    start: float
    end: float
    mu_peak: float


@dataclass(frozen=True, slots=True)
class RoadProfile:
    """A base peak adhesion with patches; ``by`` is "time" [s] or "distance" [m]."""

    mu_peak: float
    by: str = "time"
    segments: tuple[RoadSegment, ...] = ()

    def peak_at(self, t_s: float, distance_m: float) -> float:
        """The road's peak adhesion at time t and travelled distance x (later patches win)."""
        where = t_s if self.by == "time" else distance_m
        mu = self.mu_peak
        for seg in self.segments:
            if seg.start <= where < seg.end:
                mu = seg.mu_peak
        return mu
