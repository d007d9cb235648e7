"""Prometheus metrics (api.md "Operations"), on a per-app registry so tests can build many apps."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

_LATENCY_BUCKETS = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 30)


class Metrics:
    """The service's instruments.  Times in seconds."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "downwind_http_requests_total", "HTTP requests", ["method", "route", "status"], registry=r
        )
        self.latency = Histogram(
            "downwind_http_request_duration_seconds",
            "HTTP request latency",
            ["method", "route"],
            buckets=_LATENCY_BUCKETS,
            registry=r,
        )
        self.search_time = Histogram(
            "downwind_plan_search_seconds",
            "A* search time in the worker",
            ["objective"],
            buckets=_LATENCY_BUCKETS,
            registry=r,
        )
        self.expansions = Histogram(
            "downwind_plan_expansions",
            "Nodes expanded per plan",
            buckets=(10, 100, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8),
            registry=r,
        )
        self.plans = Counter(
            "downwind_plans_total", "Plans by outcome (ok or problem code)", ["outcome"], registry=r
        )
        self.cache = Counter(
            "downwind_cache_lookups_total",
            "Store lookups by kind and outcome (hit, miss, corrupt)",
            ["kind", "outcome"],
            registry=r,
        )
        self.local_cache = Counter(
            "downwind_local_terrain_lookups_total", "In-process terrain LRU lookups", ["outcome"], registry=r
        )
        self.queue_depth = Gauge("downwind_pool_queue_depth", "Plans waiting for a worker", registry=r)
        self.pending = Gauge("downwind_pool_pending", "Plans running or waiting", registry=r)
        self.pool_restarts = Counter(
            "downwind_pool_restarts_total", "Planner processes replaced after one died", registry=r
        )
        self.store_errors = Counter("downwind_store_errors_total", "Store calls that failed", registry=r)
        self.rate_limited = Counter(
            "downwind_rate_limited_total",
            "Requests refused 429 by a rate limit (requests: per client; failed_auth: per address)",
            ["limit"],
            registry=r,
        )
        self.rate_limit_errors = Counter(
            "downwind_rate_limit_store_errors_total",
            "Rate limit checks that Redis failed (counted in this process instead)",
            registry=r,
        )

    def lookup(self, kind: str, outcome: str) -> None:
        """Count a store lookup (the store's ``on_lookup`` hook)."""
        self.cache.labels(kind, outcome).inc()
