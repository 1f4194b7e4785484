"""The autopilot shell's NodeProtocol without sockets: batching, and how serve ends."""
from __future__ import annotations

import asyncio

import pytest

from firmware_py.autopilot import BATCH_BYTES, BATCH_S, NodeProtocol
from firmware_py.mavlink.link import Link

GCS = ("127.0.0.1", 14550)
PLANT = ("127.0.0.1", 40000)


class _Clock:
    def __init__(self):
        self.now = 100.0

    def time(self):
        return self.now


class _Transport:
    def __init__(self):
        self.sent, self.closed = [], False

    def sendto(self, data, dest):
        self.sent.append((bytes(data), dest))

    def close(self):
        self.closed = True


class _Node:
    """What NodeProtocol asks of an AutopilotNode."""

    def __init__(self):
        self.links = [Link("gcs", 1, 1, 0, GCS)]
        self.hil = Link("hil", 1, 1, 2, None)
        self.out: list = []
        self.serviced = 0
        self.fail = None

    def datagrams_to_send(self):
        out, self.out = self.out, []
        return out

    def get_timer(self, now):
        return now + 0.001

    def service(self, now):
        self.serviced += 1
        if self.fail:
            raise self.fail


def _protocol(node, loop, *, lockstep=True, saved=None):
    p = NodeProtocol(node, loop, lockstep=lockstep, speedup=1.0, poll_clock=True, hil_poll_s=0.0,
                     save_stamp=lambda links: saved.append(links) if saved is not None else None)
    p.transports["gcs"] = _Transport()
    p.transports["hil"] = _Transport()
    p.hil_sock = _Transport()
    return p


def test_lockstep_batches_ground_station_frames_and_sends_the_plants_at_once():
    node, clock = _Node(), _Clock()
    p = _protocol(node, clock)
    gcs, plant, hil = p.transports["gcs"], p.hil_sock, node.hil
    node.out = [(node.links[0], b"a" * 10, GCS), (hil, b"motors", PLANT), (node.links[0], b"b" * 10, GCS)]
    p.flush()
    assert plant.sent == [(b"motors", PLANT)] and gcs.sent == []           # the batch waits
    clock.now += 2 * BATCH_S
    node.out = [(node.links[0], b"c", GCS)]
    p.flush()
    assert gcs.sent == [(b"a" * 10 + b"b" * 10 + b"c", GCS)]               # BATCH_S old: sent as one
    node.out = [(node.links[0], b"x" * (BATCH_BYTES - 10), GCS), (node.links[0], b"y" * 20, GCS)]
    p.flush()
    assert gcs.sent[1:] == [(b"x" * (BATCH_BYTES - 10), GCS)]              # would not fit: the first goes
    p.flush(force=True)
    assert gcs.sent[2:] == [(b"y" * 20, GCS)]
    assert node.links[0].stats.sent == 3 and hil.stats.sent == 1


def test_real_time_sends_every_flush():
    node, clock = _Node(), _Clock()
    p = _protocol(node, clock, lockstep=False)
    node.out = [(node.links[0], b"a", GCS), (node.links[0], b"b", GCS)]
    p.flush()
    assert p.transports["gcs"].sent == [(b"ab", GCS)]


def test_serve_lets_a_cancellation_through_and_still_cleans_up():
    node, saved = _Node(), []

    async def main():
        p = _protocol(node, asyncio.get_running_loop(), saved=saved)
        task = asyncio.create_task(p.serve())
        while node.serviced < 3:
            await asyncio.sleep(0.001)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return p

    p = asyncio.run(main())
    assert saved == [node.links] and p.transports["gcs"].closed and p.transports["hil"].closed


def test_serve_ends_with_a_tasks_error():
    node, saved = _Node(), []
    node.fail = RuntimeError("the node broke")

    async def main():
        await _protocol(node, asyncio.get_running_loop(), saved=saved).serve()

    with pytest.raises(ExceptionGroup) as e:
        asyncio.run(main())
    assert e.group_contains(RuntimeError, match="the node broke") and saved == [node.links]
