#!/usr/bin/python3
"""Contract test of the Query service (and Admin.GetMapInfo's content fields) from Python.

Runs with Debian's /usr/bin/python3 (python3-grpcio, python3-protobuf); stubs are generated from
proto/ at test time. The server is the real hybridmapd on 127.0.0.1:0 with a real SQLite file;
scans are encoded with Google's reference `draco_encoder` and registered by the server, so every
version compared here was committed by the real mapping worker.

Usage: query_contract_test.py --server-bin PATH --proto-dir DIR
"""
import argparse
import math
import os
import queue
import sys
import tempfile
import threading
import time
import unittest
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import ingest_contract_test as base  # noqa: E402  (stub generation, Draco encoding, Server)

ARGS = None
pb = base.pb
MAP = "q"


def fnv1a64(chunks):
    h = 14695981039346656037
    for data in chunks:
        for b in data:
            h ^= b
            h = (h * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def room(extra=False):
    """A room corner around the sensor at the origin: floor z=-0.5, walls x=-1 and y=-1, 3 cm
    spacing; `extra` adds a wall at x=2.5 (a new tile) and a box near the corner."""
    g = [i * 0.03 for i in range(41)]
    pts = [(-1.0 + x, -1.0 + y, -0.5) for x in g for y in g]
    pts += [(-1.0, -1.0 + y, -0.5 + z) for y in g for z in g]
    pts += [(-1.0 + x, -1.0, -0.5 + z) for x in g for z in g]
    if extra:
        pts += [(2.5, -1.0 + y, -0.5 + z) for y in g for z in g]
        pts += [(-0.7 + x * 0.3, -0.7, -0.5 + z * 0.5) for x in g for z in g]
    # deterministic jitter so the voxel grid keeps a surface, not a lattice
    return [(x + 0.001 * math.sin(i), y + 0.001 * math.cos(i), z) for i, (x, y, z) in enumerate(pts)]


class Server(base.Server):
    """base.Server with extra daemon flags: the hybrid pass is off, so that only the scans this
    test uploads commit versions (the pass would add versions at times the test does not know);
    no built-in model library (the daemon's default is the one it finds), so that this test's
    uploaded models (e.g. "stool") are not refused as replacing a built-in one."""

    def __init__(self, binary, db, workdir, extra=("--hybrid-pass", "off", "--models", "none")):
        import subprocess
        real = subprocess.Popen
        base.subprocess.Popen = lambda args, **kw: real(list(args) + list(extra), **kw)
        try:
            super().__init__(binary, db, workdir)
        finally:
            base.subprocess.Popen = real


class QueryContract(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        import grpc
        cls.grpc = grpc
        cls.SC = grpc.StatusCode
        cls.tmp = tempfile.TemporaryDirectory()
        base.generate_stubs(ARGS.proto_dir, os.path.join(cls.tmp.name, "gen"))
        cls.Q, cls.A, cls.T, cls.I = pb["query"], pb["admin"], pb["types"], pb["ingest"]
        cls.server = Server(ARGS.server_bin, os.path.join(cls.tmp.name, "q.sqlite"), cls.tmp.name)
        cls.channel = grpc.insecure_channel(cls.server.address)
        grpc.channel_ready_future(cls.channel).result(timeout=10)
        cls.admin = pb["admin_grpc"].AdminStub(cls.channel)
        cls.query = pb["query_grpc"].QueryStub(cls.channel)
        cls.ingest = pb["ingest_grpc"].IngestStub(cls.channel)
        cls.admin.CreateMap(cls.A.CreateMapRequest(map_id=MAP, tile_edge_m=1.0), timeout=10)
        cls.admin.CreateMap(cls.A.CreateMapRequest(map_id="other", tile_edge_m=1.0), timeout=10)
        cls.v1 = cls.upload(MAP, 1, room())
        cls.v2 = cls.upload(MAP, 2, room(extra=True))
        cls.upload("other", 1, room(extra=True))

    @classmethod
    def tearDownClass(cls):
        cls.channel.close()
        code = cls.server.stop()
        assert code == 0, "hybridmapd exit code %d after SIGTERM" % code
        cls.tmp.cleanup()

    @classmethod
    def upload(cls, map_id, seq, points, session="py.q"):
        """Uploads one scan and reads until its registration ack; returns the version."""
        payload = base.draco_encode(points, cls.tmp.name)
        T = cls.T
        header = cls.I.ScanHeader(
            map_id=map_id, robot_id="pyrobot", session_id=session, seq=seq, stamp_ns=seq * 10**9,
            odom_pose=T.Pose(translation=T.Vector3(), rotation=T.Quaternion(w=1.0)),
            extrinsic=T.Pose(translation=T.Vector3(), rotation=T.Quaternion(w=1.0)),
            sensor_kind=T.SENSOR_KIND_TOF_CAMERA,
            encoding=T.PointCloudEncoding(codec="draco", codec_version="%d.%d" % (payload[5], payload[6]),
                                          point_count=len(points), quantization_bits=14),
            payload_bytes=len(payload), payload_crc32=zlib.crc32(payload))
        acks = list(cls.ingest.StreamScans(iter([cls.I.ScanUpload(
            header=header, chunk_index=0, chunk_count=1, data=payload)]), timeout=120))
        done = [a for a in acks if a.state in (cls.I.SCAN_STATE_REGISTERED, cls.I.SCAN_STATE_UNREGISTERED)]
        assert done and done[0].version > 0, "no registration ack: %s" % acks
        return done[0].version

    # -- helpers -------------------------------------------------------------------------------
    def expect(self, code, text, call, request, **kwargs):
        with self.assertRaises(self.grpc.RpcError) as ctx:
            result = call(request, timeout=20, **kwargs)
            if not hasattr(result, "ListFields"):
                list(result)  # a stream: the error arrives while reading
        self.assertEqual(ctx.exception.code(), code, ctx.exception.details())
        self.assertIn(text, ctx.exception.details())

    def tiles(self, version, **kwargs):
        return self.query.ListTiles(self.Q.ListTilesRequest(map_id=MAP, version=version, **kwargs),
                                    timeout=20)

    def fetch(self, keys, version):
        parts = list(self.query.GetTiles(self.Q.GetTilesRequest(map_id=MAP, keys=keys, version=version),
                                         timeout=30))
        by_key = {}
        for p in parts:
            by_key.setdefault(self.kt(p.key), []).append(p)
        return parts, by_key

    @staticmethod
    def kt(key):
        return (key.layer, key.lod, key.ix, key.iy, key.iz)

    def all_tiles(self, version):
        """{key tuple: TileInfo} over every layer and LOD."""
        out = {}
        for lod in range(4):
            answer = self.tiles(version, lod=lod, layers=["points", "structure", "objects", "meshes", "clusters"])
            self.assertEqual(answer.version, version)
            for t in answer.tiles:
                out[self.kt(t.key)] = t
        return out

    # -- tests ---------------------------------------------------------------------------------
    def test_01_list_tiles_at_a_version_and_fetch_them(self):
        self.assertGreater(self.v2, self.v1)
        latest = self.tiles(0)
        self.assertEqual(latest.version, self.v2, "0 answers at the latest committed version")
        at1 = self.tiles(self.v1)
        self.assertEqual(at1.version, self.v1)
        self.assertGreater(len(at1.tiles), 0)
        self.assertGreater(len(latest.tiles), len(at1.tiles), "the x=2.5 wall adds tiles")
        for answer in (at1, latest):
            parts, by_key = self.fetch([t.key for t in answer.tiles], answer.version)
            self.assertEqual([self.kt(p.key) for p in parts if p.part_index == 0],
                             [self.kt(t.key) for t in answer.tiles], "tiles stream in request order")
            for t in answer.tiles:
                got = by_key[self.kt(t.key)]
                self.assertEqual([p.part_index for p in got], list(range(t.parts)))
                self.assertEqual(sum(len(p.data) for p in got), t.bytes)
                self.assertEqual(sum(p.encoding.point_count for p in got), t.point_count)
                self.assertEqual(fnv1a64(p.data for p in got), t.content_hash)
                for p in got:
                    self.assertEqual((p.version, p.written_in_version, p.content_hash),
                                     (answer.version, t.written_in_version, t.content_hash))
                    self.assertEqual(p.data[:5], b"DRACO")
        # A box selects the tiles it touches, nothing else (tile edge 1 m).
        box = self.Q.BoundingBox(min=self.T.Vector3(x=2.2, y=-2, z=-2), max=self.T.Vector3(x=2.8, y=2, z=2))
        boxed = self.tiles(self.v2, bbox=box)
        self.assertGreater(len(boxed.tiles), 0)
        self.assertTrue(all(t.key.ix == 2 for t in boxed.tiles))
        self.assertEqual(len(self.tiles(self.v1, bbox=box).tiles), 0)
        # Several layers: the structure layer is empty on this map, points are listed.
        both = self.tiles(self.v2, layers=["points", "structure"])
        self.assertEqual([self.kt(t.key) for t in both.tiles], [self.kt(t.key) for t in latest.tiles])

    def test_02_list_tiles_errors(self):
        SC, R, V = self.SC, self.Q.ListTilesRequest, self.T.Vector3
        call = self.query.ListTiles
        self.expect(SC.NOT_FOUND, "nosuchmap", call, R(map_id="nosuchmap"))
        self.expect(SC.INVALID_ARGUMENT, "layer", call, R(map_id=MAP, layer="colour"))
        self.expect(SC.INVALID_ARGUMENT, "layers[1]", call, R(map_id=MAP, layers=["points", "colour"]))
        self.expect(SC.INVALID_ARGUMENT, "twice", call, R(map_id=MAP, layers=["points", "points"]))
        self.expect(SC.INVALID_ARGUMENT, "not both", call, R(map_id=MAP, layer="points", layers=["points"]))
        self.expect(SC.INVALID_ARGUMENT, "lod", call, R(map_id=MAP, lod=4))
        self.expect(SC.INVALID_ARGUMENT, "inverted", call,
                    R(map_id=MAP, bbox=self.Q.BoundingBox(min=V(x=1), max=V(x=0))))
        self.expect(SC.INVALID_ARGUMENT, "not finite", call,
                    R(map_id=MAP, bbox=self.Q.BoundingBox(min=V(x=float("nan")), max=V(x=1))))
        self.expect(SC.INVALID_ARGUMENT, "not finite", call,
                    R(map_id=MAP, bbox=self.Q.BoundingBox(min=V(), max=V(y=float("inf")))))
        self.expect(SC.INVALID_ARGUMENT, "negative", call, R(map_id=MAP, version=-1))
        self.expect(SC.OUT_OF_RANGE, "never committed", call, R(map_id=MAP, version=self.v2 + 50))

    def test_03_get_tiles_errors(self):
        SC, R, K = self.SC, self.Q.GetTilesRequest, self.Q.TileKey
        call = self.query.GetTiles
        keys = [t.key for t in self.tiles(self.v1).tiles]
        self.expect(SC.INVALID_ARGUMENT, "keys is empty", call, R(map_id=MAP))
        self.expect(SC.INVALID_ARGUMENT, "twice", call, R(map_id=MAP, keys=[keys[0], keys[0]]))
        self.expect(SC.INVALID_ARGUMENT, "keys[1]", call, R(map_id=MAP, keys=[keys[0], K(layer="colour")]))
        self.expect(SC.INVALID_ARGUMENT, "lod", call, R(map_id=MAP, keys=[K(lod=9)]))
        self.expect(SC.NOT_FOUND, "points/0/77_0_0", call, R(map_id=MAP, keys=[keys[0], K(ix=77)]))
        self.expect(SC.RESOURCE_EXHAUSTED, "4096", call,
                    R(map_id=MAP, keys=[K(ix=i) for i in range(4097)]))
        self.expect(SC.OUT_OF_RANGE, "never committed", call, R(map_id=MAP, keys=keys, version=999))
        self.expect(SC.NOT_FOUND, "nosuchmap", call, R(map_id="nosuchmap", keys=keys))
        # A key of the x=2.5 wall does not exist at v1: a key from another version (or map).
        new = [t.key for t in self.tiles(self.v2).tiles if t.key.ix == 2]
        self.expect(SC.NOT_FOUND, "does not exist at version %d" % self.v1, call,
                    R(map_id=MAP, keys=new, version=self.v1))
        other_only = self.query.ListTiles(self.Q.ListTilesRequest(map_id="other", lod=3), timeout=10)
        mine = {self.kt(t.key) for t in self.tiles(0, lod=3).tiles}
        foreign = [t.key for t in other_only.tiles if self.kt(t.key) not in mine]
        if foreign:
            self.expect(SC.NOT_FOUND, "does not exist", call, R(map_id=MAP, keys=foreign[:1]))
        # GetTile (one key) keeps its contract.
        self.expect(SC.NOT_FOUND, "does not exist", self.query.GetTile,
                    self.Q.GetTileRequest(map_id=MAP, key=K(ix=77)))

    def test_04_query_region_sends_only_missing_and_changed(self):
        at1 = self.tiles(self.v1)
        at2 = {self.kt(t.key): t for t in self.tiles(self.v2).tiles}
        known = [self.Q.KnownTile(key=t.key, content_hash=t.content_hash) for t in at1.tiles]
        far = self.Q.TileKey(layer="points", ix=-50)
        known.append(self.Q.KnownTile(key=far, content_hash=1))
        msgs = list(self.query.QueryRegion(self.Q.QueryRegionRequest(
            map_id=MAP, version=self.v2, known=known), timeout=30))
        self.assertTrue(msgs[0].HasField("summary"))
        summary = msgs[0].summary
        self.assertEqual(summary.version, self.v2)
        old = {self.kt(t.key): t.content_hash for t in at1.tiles}
        expect_send = [k for k, t in sorted(at2.items()) if old.get(k) != t.content_hash]
        self.assertEqual(sorted(self.kt(t.key) for t in summary.send), expect_send)
        self.assertGreater(len(expect_send), 0)
        self.assertEqual(summary.unchanged, len(at2) - len(expect_send))
        self.assertEqual(sorted(self.kt(k) for k in summary.drop),
                         sorted([k for k in old if k not in at2] + [self.kt(far)]))
        parts = [m.part for m in msgs[1:]]
        self.assertTrue(all(m.HasField("part") for m in msgs[1:]))
        got = {}
        for p in parts:
            got.setdefault(self.kt(p.key), []).append(p.data)
            self.assertEqual(p.version, self.v2)
        self.assertEqual(sorted(got), expect_send)
        for k, datas in got.items():
            self.assertEqual(fnv1a64(datas), at2[k].content_hash)
        # Holding everything of v2: nothing to send, nothing to drop.
        full = [self.Q.KnownTile(key=t.key, content_hash=t.content_hash) for t in self.tiles(self.v2).tiles]
        msgs = list(self.query.QueryRegion(self.Q.QueryRegionRequest(map_id=MAP, version=self.v2, known=full),
                                           timeout=30))
        self.assertEqual(len(msgs), 1)
        self.assertEqual((len(msgs[0].summary.send), len(msgs[0].summary.drop), msgs[0].summary.unchanged),
                         (0, 0, len(full)))
        # Errors.
        SC, R = self.SC, self.Q.QueryRegionRequest
        self.expect(SC.INVALID_ARGUMENT, "twice", self.query.QueryRegion, R(map_id=MAP, known=[known[0], known[0]]))
        self.expect(SC.INVALID_ARGUMENT, "known[0].key", self.query.QueryRegion,
                    R(map_id=MAP, known=[self.Q.KnownTile(key=self.Q.TileKey(layer="colour"))]))
        self.expect(SC.OUT_OF_RANGE, "never committed", self.query.QueryRegion, R(map_id=MAP, version=999))
        self.expect(SC.INVALID_ARGUMENT, "inverted", self.query.QueryRegion,
                    R(map_id=MAP, bbox=self.Q.BoundingBox(min=self.T.Vector3(z=1), max=self.T.Vector3())))

    def test_05_diff_equals_the_two_listings(self):
        before, after = self.all_tiles(self.v1), self.all_tiles(self.v2)
        diff = self.query.GetDiff(self.Q.GetDiffRequest(map_id=MAP, from_version=self.v1, to_version=self.v2),
                                  timeout=30)
        self.assertEqual((diff.from_version, diff.to_version), (self.v1, self.v2))
        C = self.Q
        expected = {}
        for k, t in after.items():
            if k not in before:
                expected[k] = (C.CHANGE_KIND_ADDED, 0, t.content_hash)
            elif before[k].content_hash != t.content_hash:
                expected[k] = (C.CHANGE_KIND_CHANGED, before[k].content_hash, t.content_hash)
        for k, t in before.items():
            if k not in after:
                expected[k] = (C.CHANGE_KIND_REMOVED, t.content_hash, 0)
        got = {self.kt(c.key): (c.kind, c.from_hash, c.to_hash) for c in diff.tiles}
        self.assertEqual(got, expected)
        self.assertIn(C.CHANGE_KIND_ADDED, [v[0] for v in got.values()])
        # From the empty map: everything is added; to latest by default.
        full = self.query.GetDiff(self.Q.GetDiffRequest(map_id=MAP, from_version=0), timeout=30)
        self.assertEqual(full.to_version, self.v2)
        self.assertEqual(len(full.tiles), len(after))
        self.assertTrue(all(c.kind == C.CHANGE_KIND_ADDED for c in full.tiles))
        same = self.query.GetDiff(self.Q.GetDiffRequest(map_id=MAP, from_version=self.v2, to_version=self.v2))
        self.assertEqual(len(same.tiles), 0)
        only3 = self.query.GetDiff(self.Q.GetDiffRequest(map_id=MAP, from_version=0, lods=[3]))
        self.assertTrue(all(c.key.lod == 3 for c in only3.tiles))
        SC, R = self.SC, self.Q.GetDiffRequest
        self.expect(SC.INVALID_ARGUMENT, "after to_version", self.query.GetDiff,
                    R(map_id=MAP, from_version=self.v2, to_version=self.v1))
        self.expect(SC.OUT_OF_RANGE, "never committed", self.query.GetDiff, R(map_id=MAP, to_version=999))
        self.expect(SC.INVALID_ARGUMENT, "lods[0]", self.query.GetDiff, R(map_id=MAP, lods=[4]))
        self.expect(SC.INVALID_ARGUMENT, "from_version", self.query.GetDiff, R(map_id=MAP, from_version=-2))

    def test_06_watch_replays_history_and_follows_new_versions(self):
        diff12 = {self.kt(c.key) for c in self.query.GetDiff(
            self.Q.GetDiffRequest(map_id=MAP, from_version=self.v1, to_version=self.v2)).tiles}
        events = queue.Queue()
        call = self.query.WatchMap(self.Q.WatchMapRequest(map_id=MAP, from_version=0), timeout=60)

        def reader():
            try:
                for e in call:
                    events.put(e)
            except self.grpc.RpcError as e:
                events.put(e)

        thread = threading.Thread(target=reader, daemon=True)
        thread.start()
        info = self.admin.GetMapInfo(self.A.GetMapInfoRequest(map_id=MAP), timeout=10)
        causes = {v.version: v.cause for v in info.versions}
        seen = []
        while not seen or seen[-1].version < self.v2:
            seen.append(events.get(timeout=20))
        self.assertEqual([e.version for e in seen], sorted(causes)[:len(seen)],
                         "one event per version (every version of this map touches tiles), in order")
        self.assertTrue(all(e.cause == causes[e.version] and e.created_ns > 0 for e in seen))
        e2 = seen[-1]
        self.assertEqual(e2.version, self.v2)
        self.assertTrue(diff12 <= {self.kt(k) for k in e2.changed},
                        "every tile the diff shows changed is in the version's event")
        # A new version is pushed to the open stream.
        v3 = self.upload(MAP, 3, room(extra=True))
        e3 = events.get(timeout=30)
        self.assertEqual(e3.version, v3)
        self.assertGreater(len(e3.changed), 0)
        call.cancel()
        thread.join(timeout=10)
        # A watcher that does not read holds nothing back: the next commit goes through, and the
        # watcher later reads every version in order.
        slow = self.query.WatchMap(self.Q.WatchMapRequest(map_id=MAP, from_version=self.v2), timeout=60)
        v4 = self.upload(MAP, 4, room(extra=True))
        got = []
        while not got or got[-1] < v4:
            got.append(next(slow).version)
        self.assertEqual(got, sorted(set(got)))
        self.assertEqual((got[0], got[-1]), (v3, v4))
        slow.cancel()
        # A region nothing touches gets no events (the call ends at its deadline).
        far = self.Q.BoundingBox(min=self.T.Vector3(x=40, y=40, z=40), max=self.T.Vector3(x=41, y=41, z=41))
        quiet = self.query.WatchMap(self.Q.WatchMapRequest(map_id=MAP, from_version=0, bbox=far), timeout=1.5)
        with self.assertRaises(self.grpc.RpcError) as ctx:
            list(quiet)
        self.assertEqual(ctx.exception.code(), self.SC.DEADLINE_EXCEEDED)
        # Resuming after v2 starts at v3.
        resumed = self.query.WatchMap(self.Q.WatchMapRequest(map_id=MAP, from_version=self.v2), timeout=20)
        self.assertEqual(next(resumed).version, v3)
        resumed.cancel()
        SC, R = self.SC, self.Q.WatchMapRequest
        self.expect(SC.OUT_OF_RANGE, "never committed", self.query.WatchMap, R(map_id=MAP, from_version=999))
        self.expect(SC.INVALID_ARGUMENT, "layers[0]", self.query.WatchMap, R(map_id=MAP, layers=["colour"]))
        self.expect(SC.NOT_FOUND, "nosuchmap", self.query.WatchMap, R(map_id="nosuchmap"))

    def test_07_occupancy_grid(self):
        R, V = self.Q.GetOccupancyGridRequest, self.T.Vector3
        box = self.Q.BoundingBox(min=V(x=-1.5, y=-1.5), max=V(x=1.5, y=1.5))
        grid = self.query.GetOccupancyGrid(R(map_id=MAP, bbox=box, resolution_m=0.1, min_z=-0.3, max_z=1.0,
                                             version=self.v1), timeout=30)
        self.assertEqual((grid.width, grid.height, grid.version), (30, 30, self.v1))
        self.assertEqual(len(grid.cells), 900)
        cells = [c - 256 if c > 127 else c for c in grid.cells]

        def at(x, y):
            return cells[int((y + 1.5) / 0.1) * 30 + int((x + 1.5) / 0.1)]

        self.assertEqual(at(-0.99, 0.0), 100, "wall x=-1 occupied")
        self.assertEqual(at(0.0, -0.99), 100, "wall y=-1 occupied")
        self.assertEqual(at(-0.5, -0.5), 0, "between the sensor and the corner: free")
        self.assertEqual(at(1.2, 1.2), -1, "no return there: unknown")
        self.assertEqual(at(-1.3, 0.0), -1, "behind the wall: unknown")
        self.assertEqual(grid.occupied, sum(1 for c in cells if c == 100))
        self.assertEqual(grid.free, sum(1 for c in cells if c == 0))
        self.assertEqual(grid.poses, 1)
        SC = self.SC
        self.expect(SC.INVALID_ARGUMENT, "resolution_m", self.query.GetOccupancyGrid,
                    R(map_id=MAP, bbox=box, resolution_m=-0.1))
        self.expect(SC.INVALID_ARGUMENT, "resolution_m", self.query.GetOccupancyGrid, R(map_id=MAP, bbox=box))
        self.expect(SC.INVALID_ARGUMENT, "min_z > max_z", self.query.GetOccupancyGrid,
                    R(map_id=MAP, bbox=box, resolution_m=0.1, min_z=1, max_z=0))
        self.expect(SC.INVALID_ARGUMENT, "bbox is missing", self.query.GetOccupancyGrid,
                    R(map_id=MAP, resolution_m=0.1))
        self.expect(SC.RESOURCE_EXHAUSTED, "cells", self.query.GetOccupancyGrid,
                    R(map_id=MAP, bbox=self.Q.BoundingBox(min=V(x=-500, y=-500), max=V(x=500, y=500)),
                      resolution_m=0.05))
        self.expect(SC.OUT_OF_RANGE, "never committed", self.query.GetOccupancyGrid,
                    R(map_id=MAP, bbox=box, resolution_m=0.1, version=999))

    def test_08_map_info_content(self):
        info = self.admin.GetMapInfo(self.A.GetMapInfoRequest(map_id=MAP), timeout=10)
        versions = [v.version for v in info.versions]
        self.assertEqual(versions, sorted(versions, reverse=True))
        self.assertEqual(versions[0], info.version)
        self.assertTrue(all(v.cause and v.created_ns > 0 for v in info.versions))
        tiles = self.all_tiles(info.version)
        self.assertEqual(info.tiles, len(tiles))
        self.assertEqual(info.tile_bytes, sum(t.bytes for t in tiles.values()))
        for layer in info.layers:
            mine = [t for k, t in tiles.items() if k[0] == layer.layer and k[1] == layer.lod]
            self.assertEqual((layer.tiles, layer.bytes, layer.points),
                             (len(mine), sum(t.bytes for t in mine), sum(t.point_count for t in mine)))
        pts = [t for k, t in tiles.items() if k[0] == "points" and k[1] == 0]
        self.assertEqual(info.bounds_min.x, min(t.key.ix for t in pts) * 1.0)
        self.assertEqual(info.bounds_max.x, (max(t.key.ix for t in pts) + 1) * 1.0)

    @staticmethod
    def objects_payload(objects):
        """Objects-layer tile part, encoded here from docs/hybrid_map_format.md (an independent
        writer of the format)."""
        import struct
        st = lambda text: struct.pack("<H", len(text.encode())) + text.encode()
        body = b""
        for o in objects:
            body += st(o["id"]) + st(o["model_id"]) + st(o["class"])
            body += struct.pack("<3d4d3dd3d3dQd", *o["position"], *o["rotation"], *o["size"],
                                o["confidence"], *o["bbox_min"], *o["bbox_max"], o["cluster_id"],
                                o["fitness"])
        return b"HMHL" + struct.pack("<BBHII", 1, 2, 0, len(objects), len(body)) + body

    def write_objects_version(self, map_id, tiles, version=1):
        """Commits `version` of a map without scans, straight into the SQLite file (WAL: beside the
        running server; no worker writes such a map): `tiles` maps ix -> the objects tile payload
        of (ix, 0, 0) at that version (None: the tile is removed); other tiles stay as they were."""
        import sqlite3
        con = sqlite3.connect(os.path.join(self.tmp.name, "q.sqlite"), timeout=10)
        with con:
            mid = con.execute("SELECT id FROM maps WHERE name = ?", (map_id,)).fetchone()[0]
            put = sum(1 for p in tiles.values() if p is not None)
            con.execute("INSERT INTO map_versions(map_id, version, cause, created_ns, scan_id, tiles_put, "
                        "tiles_removed) VALUES (?, ?, 'objects from the contract test', ?, NULL, ?, ?)",
                        (mid, version, time.time_ns(), put, len(tiles) - put))
            for ix, payload in tiles.items():
                con.execute("UPDATE tiles SET valid_to = ? WHERE map_id = ? AND layer = 2 AND lod = 0 AND "
                            "ix = ? AND iy = 0 AND iz = 0 AND valid_to IS NULL", (version, mid, ix))
                if payload is None:
                    continue
                h = fnv1a64([payload])
                con.execute("INSERT INTO tiles(map_id, layer, lod, ix, iy, iz, part, valid_from, codec, "
                            "codec_version, point_count, content_hash, payload_bytes, payload) VALUES "
                            "(?, 2, 0, ?, 0, 0, 0, ?, 'hybridmap-layer', '1', 0, ?, ?, ?)",
                            (mid, ix, version, h - (1 << 64) if h >= (1 << 63) else h, len(payload), payload))
        con.close()

    def test_09_objects_and_models(self):
        SC, R, V = self.SC, self.Q.ListObjectsRequest, self.T.Vector3
        self.admin.CreateMap(self.A.CreateMapRequest(map_id="objs", tile_edge_m=4.0), timeout=10)
        empty = self.query.ListObjects(R(map_id="objs"), timeout=10)
        self.assertEqual((empty.version, len(empty.objects)), (0, 0))
        objects = [
            dict(id="obj-2", model_id="chair_plastic", **{"class": "chair"}, position=(1.0, 2.0, 0.0),
                 rotation=(0.0, 0.0, 0.38268343236508984, 0.9238795325112867), size=(0.5, 0.5, 0.9),
                 confidence=0.8, bbox_min=(0.7, 1.7, 0.0), bbox_max=(1.3, 2.3, 0.9), cluster_id=7, fitness=0.01),
            dict(id="obj-1", model_id="table", **{"class": "table"}, position=(3.0, 1.0, 0.0),
                 rotation=(0.0, 0.0, 0.0, 1.0), size=(1.2, 0.8, 0.75), confidence=0.9,
                 bbox_min=(2.4, 0.6, 0.0), bbox_max=(3.6, 1.4, 0.75), cluster_id=8, fitness=0.02),
            dict(id="obj-3", model_id="chair", **{"class": "chair"}, position=(3.5, 3.5, 0.0),
                 rotation=(0.0, 0.0, 0.0, 1.0), size=(0.5, 0.5, 0.9), confidence=0.6,
                 bbox_min=(3.25, 3.25, 0.0), bbox_max=(3.75, 3.75, 0.9), cluster_id=9, fitness=0.03)]
        self.write_objects_version("objs", {0: self.objects_payload(objects)})
        answer = self.query.ListObjects(R(map_id="objs"), timeout=10)
        self.assertEqual(answer.version, 1)
        self.assertEqual([o.object_id for o in answer.objects], ["obj-1", "obj-2", "obj-3"])
        chair = answer.objects[1]
        self.assertEqual((chair.class_name, chair.model_id, chair.score), ("chair", "chair_plastic", 0.8))
        self.assertEqual((chair.pose.translation.x, chair.pose.translation.y), (1.0, 2.0))
        self.assertAlmostEqual(chair.pose.rotation.z, 0.38268343236508984, places=12)
        self.assertEqual((chair.bbox.min.x, chair.bbox.max.z, chair.size.z, chair.fitness_rmse_m),
                         (0.7, 0.9, 0.9, 0.01))
        chairs = self.query.ListObjects(R(map_id="objs", class_name="chair"), timeout=10)
        self.assertEqual([o.object_id for o in chairs.objects], ["obj-2", "obj-3"])
        boxed = self.query.ListObjects(R(map_id="objs", bbox=self.Q.BoundingBox(min=V(x=2, y=0, z=-1),
                                                                                  max=V(x=4, y=4, z=1))))
        self.assertEqual([o.object_id for o in boxed.objects], ["obj-1", "obj-3"])
        self.expect(SC.OUT_OF_RANGE, "never committed", self.query.ListObjects, R(map_id="objs", version=2))
        self.expect(SC.INVALID_ARGUMENT, "inverted", self.query.ListObjects,
                    R(map_id="objs", bbox=self.Q.BoundingBox(min=V(x=1), max=V())))
        self.expect(SC.NOT_FOUND, "nosuchmap", self.query.ListObjects, R(map_id="nosuchmap"))
        # A damaged objects tile is reported, not served.
        self.admin.CreateMap(self.A.CreateMapRequest(map_id="badobjs"), timeout=10)
        self.write_objects_version("badobjs", {0: self.objects_payload(objects)[:-5]})
        self.expect(SC.DATA_LOSS, "does not decode", self.query.ListObjects, R(map_id="badobjs"))
        # Models: an uploaded model comes back byte for byte.
        ply = (b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
               b"property float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n"
               b"0 0 0\n0.4 0 0\n0 0.3 0\n0 0 0.5\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
        self.admin.UploadModel(self.A.UploadModelRequest(map_id="objs", model_id="stool", class_name="chair",
                                                         mesh_ply=ply), timeout=10)
        M = self.Q.GetModelRequest
        model = self.query.GetModel(M(map_id="objs", model_id="stool"), timeout=10)
        self.assertEqual((model.model_id, model.class_name, model.mesh, model.uploaded, model.mesh_format),
                         ("stool", "chair", ply, True, "ply"))
        self.assertAlmostEqual(model.size.x, 0.4, places=6)
        self.assertAlmostEqual(model.size.z, 0.5, places=6)
        self.expect(SC.NOT_FOUND, "sofa", self.query.GetModel, M(map_id="objs", model_id="sofa"))
        self.expect(SC.INVALID_ARGUMENT, "model_id", self.query.GetModel, M(map_id="objs", model_id="bad id!"))
        self.expect(SC.NOT_FOUND, "nosuchmap", self.query.GetModel, M(map_id="nosuchmap", model_id="stool"))

    def test_09a_diff_lists_object_changes(self):
        """GetDiff's objects: added / changed / removed by id, with both versions' records."""
        SC, R, V = self.SC, self.Q.GetDiffRequest, self.T.Vector3
        self.admin.CreateMap(self.A.CreateMapRequest(map_id="objdiff", tile_edge_m=4.0), timeout=10)
        def obj(oid, x, y, model="chair", conf=0.5):
            return dict(id=oid, model_id=model, **{"class": model}, position=(x, y, 0.0),
                        rotation=(0.0, 0.0, 0.0, 1.0), size=(0.5, 0.5, 0.9), confidence=conf,
                        bbox_min=(x - 0.25, y - 0.25, 0.0), bbox_max=(x + 0.25, y + 0.25, 0.9),
                        cluster_id=1, fitness=0.01)
        # v1: tile 0 holds a, b; tile 1 holds c; tile 2 holds d.
        self.write_objects_version("objdiff", {0: self.objects_payload([obj("a", 1, 1), obj("b", 2, 2)]),
                                               1: self.objects_payload([obj("c", 5, 1)]),
                                               2: self.objects_payload([obj("d", 9, 1)])}, version=1)
        # v2: a's confidence changes, b is gone, e is new (tile 0); tile 1 untouched; tile 2 removed.
        self.write_objects_version("objdiff", {0: self.objects_payload([obj("a", 1, 1, conf=0.9),
                                                                        obj("e", 3, 3, "stool")]),
                                               2: None}, version=2)
        diff = self.query.GetDiff(R(map_id="objdiff", from_version=1, to_version=2), timeout=10)
        self.assertEqual([(c.object_id, c.kind) for c in diff.objects],
                         [("a", self.Q.CHANGE_KIND_CHANGED), ("b", self.Q.CHANGE_KIND_REMOVED),
                          ("d", self.Q.CHANGE_KIND_REMOVED), ("e", self.Q.CHANGE_KIND_ADDED)])
        a, b, d, e = diff.objects
        self.assertEqual((getattr(a, "from").score, a.to.score), (0.5, 0.9))
        self.assertEqual((getattr(a, "from").pose.translation.x, a.to.pose.translation.x), (1.0, 1.0))
        self.assertFalse(b.HasField("to"))
        self.assertEqual((getattr(b, "from").model_id, getattr(b, "from").pose.translation.y), ("chair", 2.0))
        self.assertEqual(getattr(d, "from").pose.translation.x, 9.0)
        self.assertFalse(e.HasField("from"))
        self.assertEqual((e.to.model_id, e.to.class_name, e.to.bbox.max.x), ("stool", "stool", 3.25))
        # The tiles beside them: tile 0 changed, tile 2 removed, tile 1 not listed.
        self.assertEqual([(t.key.layer, t.key.ix, t.kind) for t in diff.tiles],
                         [("objects", 0, self.Q.CHANGE_KIND_CHANGED), ("objects", 2, self.Q.CHANGE_KIND_REMOVED)])
        # A bbox keeps the objects whose position at either version is inside it.
        boxed = self.query.GetDiff(R(map_id="objdiff", from_version=1, to_version=2,
                                     bbox=self.Q.BoundingBox(min=V(x=2.5, y=2.5, z=-1), max=V(x=10, y=4, z=1))),
                                   timeout=10)
        self.assertEqual([c.object_id for c in boxed.objects], ["e"])
        # Layers without "objects", or lods without 0: no object changes.
        self.assertEqual(len(self.query.GetDiff(R(map_id="objdiff", from_version=1, to_version=2,
                                                  layers=["points"]), timeout=10).objects), 0)
        self.assertEqual(len(self.query.GetDiff(R(map_id="objdiff", from_version=1, to_version=2,
                                                  lods=[1]), timeout=10).objects), 0)
        # From the empty map: every object of v2 added.
        full = self.query.GetDiff(R(map_id="objdiff", from_version=0, to_version=2), timeout=10)
        self.assertEqual([(c.object_id, c.kind) for c in full.objects],
                         [(i, self.Q.CHANGE_KIND_ADDED) for i in ("a", "c", "e")])
        self.expect(SC.INVALID_ARGUMENT, "after to_version", self.query.GetDiff,
                    R(map_id="objdiff", from_version=2, to_version=1))

    def test_09b_cli(self):
        """`hybridmap tiles|diff|grid|render|watch` against the same server."""
        import json
        import struct
        import subprocess
        if not ARGS.cli_bin:
            self.skipTest("no --cli-bin")
        run = lambda *a: subprocess.run([ARGS.cli_bin, *a, "--server", self.server.address],
                                        check=True, capture_output=True, text=True, timeout=60).stdout
        tiles = json.loads(run("tiles", MAP, "--json", "--version", str(self.v1)))
        rpc = self.tiles(self.v1)
        self.assertEqual(tiles["version"], self.v1)
        self.assertEqual([(t["key"]["ix"], t["key"]["iy"], t["key"]["iz"], int(t["content_hash"], 16))
                          for t in tiles["tiles"]],
                         [(t.key.ix, t.key.iy, t.key.iz, t.content_hash) for t in rpc.tiles])
        human = run("tiles", MAP, "--version", str(self.v1))
        self.assertIn("version %d: %d tiles" % (self.v1, len(rpc.tiles)), human)
        diff = json.loads(run("diff", MAP, "--from", str(self.v1), "--version", str(self.v2), "--json"))
        rpc_diff = self.query.GetDiff(self.Q.GetDiffRequest(map_id=MAP, from_version=self.v1, to_version=self.v2))
        self.assertEqual(len(diff["tiles"]), len(rpc_diff.tiles))
        # Object changes (the map of test_09a): kind, id and both records.
        objs = json.loads(run("diff", "objdiff", "--from", "1", "--version", "2", "--json"))["objects"]
        self.assertEqual([(o["kind"], o["object_id"]) for o in objs],
                         [("changed", "a"), ("removed", "b"), ("removed", "d"), ("added", "e")])
        self.assertEqual((objs[0]["from"]["score"], objs[0]["to"]["score"], objs[3]["to"]["model_id"]),
                         (0.5, 0.9, "stool"))
        self.assertEqual(objs[1]["from"]["position"], [2.0, 2.0, 0.0])
        self.assertNotIn("to", objs[1])
        self.assertIn("added    object e (stool, stool) at 3.00, 3.00, 0.00",
                      run("diff", "objdiff", "--from", "1", "--version", "2"))
        base = os.path.join(self.tmp.name, "gridmap")
        grid = json.loads(run("grid", MAP, "--bbox", "-1.5,-1.5,-1,1.5,1.5,2", "--resolution", "0.1",
                              "--min-z", "-0.3", "--max-z", "1.0", "--version", str(self.v1),
                              "--out", base, "--json"))
        with open(base + ".pgm", "rb") as f:
            data = f.read()
        self.assertTrue(data.startswith(b"P5\n"))
        header = data.split(b"\n", 4)
        self.assertEqual(header[2], b"30 30")
        pixels = header[4]
        self.assertEqual(len(pixels), 900)
        # Row 0 of the PGM is the top (max y): the wall y=-1 is in the bottom rows.
        self.assertEqual(pixels.count(bytes([0])), grid["occupied"])
        self.assertEqual(pixels.count(bytes([254])), grid["free"])
        row_of_wall = 29 - int((-0.99 + 1.5) / 0.1)
        self.assertEqual(pixels[row_of_wall * 30 + int((0.0 + 1.5) / 0.1)], 0)
        with open(base + ".yaml") as f:
            yaml_text = f.read()
        self.assertIn("image: gridmap.pgm", yaml_text)
        self.assertIn("resolution: 0.1", yaml_text)
        self.assertIn("origin: [-1.5, -1.5, 0]", yaml_text)
        png = os.path.join(self.tmp.name, "map.png")
        rendered = json.loads(run("render", MAP, "--out", png, "--pixel", "0.05", "--json"))
        with open(png, "rb") as f:
            head = f.read(24)
        self.assertEqual(head[:8], b"\x89PNG\r\n\x1a\n")
        self.assertEqual(struct.unpack(">II", head[16:24]), (rendered["width"], rendered["height"]))
        self.assertGreater(rendered["points_drawn"], 0)
        lines = run("watch", MAP, "--version", "0", "--count", "2", "--json").strip().splitlines()
        self.assertEqual([json.loads(l)["version"] for l in lines][:1], [1])
        bad = subprocess.run([ARGS.cli_bin, "tiles", MAP, "--bbox", "1,0,0,0,0,0", "--server",
                              self.server.address], capture_output=True, text=True, timeout=30)
        self.assertEqual(bad.returncode, 2)
        self.assertIn("inverted", bad.stderr)

    def test_10_compacted_versions_answer_out_of_range_with_the_oldest(self):
        before = self.tiles(0)
        result = self.admin.CompactMap(self.A.CompactMapRequest(map_id=MAP, keep_last=1), timeout=10)
        oldest = result.oldest_version
        self.assertGreater(oldest, self.v1)
        text = "oldest readable version is %d" % oldest
        SC = self.SC
        self.expect(SC.OUT_OF_RANGE, text, self.query.ListTiles, self.Q.ListTilesRequest(map_id=MAP, version=self.v1))
        self.expect(SC.OUT_OF_RANGE, text, self.query.GetTiles,
                    self.Q.GetTilesRequest(map_id=MAP, keys=[before.tiles[0].key], version=self.v1))
        self.expect(SC.OUT_OF_RANGE, text, self.query.GetDiff, self.Q.GetDiffRequest(map_id=MAP, from_version=0))
        self.expect(SC.OUT_OF_RANGE, text, self.query.WatchMap, self.Q.WatchMapRequest(map_id=MAP, from_version=self.v1))
        self.assertEqual(self.tiles(oldest), before, "the kept version reads the same")


def main():
    global ARGS
    parser = argparse.ArgumentParser()
    parser.add_argument("--server-bin", required=True)
    parser.add_argument("--proto-dir", required=True)
    parser.add_argument("--cli-bin", default="")
    ARGS, rest = parser.parse_known_args()
    base.ARGS = ARGS
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


if __name__ == "__main__":
    main()
