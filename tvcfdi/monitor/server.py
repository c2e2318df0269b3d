"""The monitor's web page and its live data: an aiohttp server on loopback
(docs/monitor.md). ``GET /`` the page (page.html: plain HTML and a small
canvas plot, no file fetched from anywhere else), ``GET /meta`` the design
(axes, residuals with units and thresholds, banks, fault names, state
names), ``GET /events`` server-sent events, one JSON batch every
:data:`BATCH_S`: the new samples (decimated to at most :data:`MAX_POINTS_S`
points per second), the latest status words and the frame counters.
"""
from __future__ import annotations

import asyncio
import json
import math
import threading
from pathlib import Path

from aiohttp import web

BATCH_S = 0.1
MAX_POINTS_S = 250
PAGE = Path(__file__).with_name("page.html")


class Hub:
    """Samples from the source thread to the pages: a lock, the last
    :data:`KEEP` decimated samples (each page reads from its own position),
    the latest status, the counters, whether the source ended."""

    KEEP = 20000

    def __init__(self, meta, sample_time):
        self.meta = meta
        self.lock = threading.Lock()
        self.kept = []
        self.first = 0                  # index of kept[0] among all decimated samples
        self.latest = None
        self.count = 0
        self.stats = {}
        self.done = None
        self.connected = threading.Event()     # a page reads the events
        self.every = max(1, int(round(1.0 / (MAX_POINTS_S * sample_time))))

    def add(self, sample, stats):
        with self.lock:
            self.count += 1
            self.latest = sample
            self.stats = dict(stats.counts)
            if self.count % self.every == 0:
                self.kept.append(sample)
                if len(self.kept) > self.KEEP:
                    drop = len(self.kept) - self.KEEP
                    del self.kept[:drop]
                    self.first += drop

    def finish(self, message):
        with self.lock:
            self.done = message

    def batch(self, since):
        """``(JSON-able batch of the samples from index since, the next index)``."""
        with self.lock:
            new = self.kept[max(0, since - self.first):]
            nxt = self.first + len(self.kept)
            latest, count, stats, done = self.latest, self.count, dict(self.stats), self.done
        return nxt, {"t": [s.time for s in new], "r": [[_finite(v) for v in s.residuals] for s in new],
                "status": [int(w) for w in latest.status] if latest is not None else None,
                "time": latest.time if latest is not None else None,
                "samples": count, "stats": stats, "done": done}


def _finite(v):
    """A JSON number, or null for NaN / infinity (a residual not received)."""
    v = float(v)
    return v if math.isfinite(v) else None


def make_app(hub):
    """The aiohttp application of a :class:`Hub`."""
    async def page(request):
        return web.Response(text=PAGE.read_text(), content_type="text/html")

    async def meta(request):
        return web.json_response(hub.meta)

    async def events(request):
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"})
        await resp.prepare(request)
        hub.connected.set()
        since = 0
        try:
            while True:
                since, batch = hub.batch(since)
                await resp.write(f"data: {json.dumps(batch)}\n\n".encode())
                await asyncio.sleep(BATCH_S)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return resp

    app = web.Application()
    app.router.add_get("/", page)
    app.router.add_get("/meta", meta)
    app.router.add_get("/events", events)
    return app


async def serve(hub, host, port, ready):
    """Serve until cancelled; ``ready(url)`` once listening."""
    runner = web.AppRunner(make_app(hub))
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    sock = site._server.sockets[0]
    ready(f"http://{host}:{sock.getsockname()[1]}/")
    try:
        while True:
            await asyncio.sleep(3600)
    finally:
        await runner.cleanup()
