"""Prometheus metrics of one app instance (its own registry, so several apps can live in one process)."""

from __future__ import annotations

from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

__all__ = ["Metrics"]

_PHASES = ("queue_wait", "mesh_preparation", "sdf", "annealing", "closing", "total")


class Metrics:
    """Request latency by route, job durations by phase, queue depth, SDF cache hits/misses, jobs by status."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Histogram("reachgrasp_http_request_duration_seconds", "HTTP request latency by route.",
                                  ["method", "route", "status"], registry=self.registry,
                                  buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30))
        self.job_phase = Histogram("reachgrasp_job_phase_seconds", "Plan job durations by phase.", ["phase"],
                                   registry=self.registry,
                                   buckets=(0.01, 0.05, 0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600))
        self.jobs = Counter("reachgrasp_jobs_finished", "Plan jobs by final status.", ["status"],
                            registry=self.registry)
        self.sdf_cache = Counter("reachgrasp_sdf_cache", "Reachability field lookups of plan jobs by outcome.",
                                 ["outcome"], registry=self.registry)
        self.queue_depth = Gauge("reachgrasp_queue_depth", "Plan jobs waiting for a runner.", registry=self.registry)
        for s in ("succeeded", "failed", "cancelled"):
            self.jobs.labels(s)
        for o in ("hit", "miss"):
            self.sdf_cache.labels(o)

    def job_finished(self, status: str, timings: Any) -> None:
        self.jobs.labels(status).inc()
        for ph in _PHASES:
            v = getattr(timings, ph, None)
            if v is not None:
                self.job_phase.labels(ph).observe(float(v))
        hit = getattr(timings, "sdf_cache_hit", None)
        if hit is not None:
            self.sdf_cache.labels("hit" if hit else "miss").inc()

    def render(self) -> bytes:
        return generate_latest(self.registry)
