#!/usr/bin/python3
"""Contract test of hybridmap.v1 from a second language.

Runs with Debian's /usr/bin/python3 (python3-grpcio, python3-protobuf). The stubs are generated
from proto/ at test time with protoc and grpc_python_plugin; the Draco payload comes from Google's
reference encoder (`draco_encoder`, Debian package `draco`), so the server is checked against an
independent implementation of the codec. The server is the real hybridmapd process on
127.0.0.1:0 with a real SQLite file.

Usage: ingest_contract_test.py --server-bin PATH --proto-dir DIR
"""
import argparse
import os
import random
import signal
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
import unittest
import zlib

ARGS = None
pb = {}  # generated modules


def generate_stubs(proto_dir, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    protos = [os.path.join("hybridmap", "v1", f)
              for f in ("types.proto", "ingest.proto", "admin.proto", "query.proto", "access.proto")]
    subprocess.run(
        ["protoc", f"--proto_path={proto_dir}", f"--python_out={out_dir}", f"--grpc_out={out_dir}",
         "--plugin=protoc-gen-grpc=/usr/bin/grpc_python_plugin", *protos],
        check=True)
    sys.path.insert(0, out_dir)
    from hybridmap.v1 import types_pb2, ingest_pb2, ingest_pb2_grpc, admin_pb2, admin_pb2_grpc
    from hybridmap.v1 import query_pb2, query_pb2_grpc, access_pb2, access_pb2_grpc
    pb.update(query=query_pb2, query_grpc=query_pb2_grpc, access=access_pb2,
              access_grpc=access_pb2_grpc)
    pb.update(types=types_pb2, ingest=ingest_pb2, ingest_grpc=ingest_pb2_grpc,
              admin=admin_pb2, admin_grpc=admin_pb2_grpc)


def draco_encode(points, workdir, qp=14):
    """Encodes an (N,3) list with the reference draco_encoder via an ASCII PLY."""
    ply = os.path.join(workdir, "scan.ply")
    drc = os.path.join(workdir, "scan.drc")
    with open(ply, "w") as f:
        f.write("ply\nformat ascii 1.0\nelement vertex %d\n" % len(points))
        f.write("property float x\nproperty float y\nproperty float z\nend_header\n")
        for p in points:
            f.write("%.6f %.6f %.6f\n" % p)
    subprocess.run(["draco_encoder", "-point_cloud", "-i", ply, "-o", drc, "-qp", str(qp)],
                   check=True, stdout=subprocess.DEVNULL)
    with open(drc, "rb") as f:
        return f.read()


class Server:
    def __init__(self, binary, db, workdir, extra_args=(), env=None):
        self.port_file = os.path.join(workdir, "port")
        if os.path.exists(self.port_file):
            os.remove(self.port_file)
        self.proc = subprocess.Popen(
            [binary, "--listen", "127.0.0.1:0", "--db", db, "--port-file", self.port_file,
             "--log-level", "warn", *extra_args], env=env)
        deadline = time.time() + 20
        while not os.path.exists(self.port_file):
            if self.proc.poll() is not None or time.time() > deadline:
                raise RuntimeError("hybridmapd did not start")
            time.sleep(0.05)
        with open(self.port_file) as f:
            self.port = int(f.read().strip())
        self.address = "127.0.0.1:%d" % self.port

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=20)


class IngestContractTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        import grpc
        cls.grpc = grpc
        cls.tmp = tempfile.TemporaryDirectory()
        generate_stubs(ARGS.proto_dir, os.path.join(cls.tmp.name, "gen"))
        cls.db = os.path.join(cls.tmp.name, "map.sqlite")
        cls.server = Server(ARGS.server_bin, cls.db, cls.tmp.name)
        cls.channel = grpc.insecure_channel(cls.server.address)
        grpc.channel_ready_future(cls.channel).result(timeout=10)
        cls.admin = pb["admin_grpc"].AdminStub(cls.channel)
        cls.ingest = pb["ingest_grpc"].IngestStub(cls.channel)
        # A corner of a room as a scanner sees it: floor and two walls sampled every 3 cm, with a
        # little noise (a uniform random cloud would be filtered away as outliers).
        rng = random.Random(5)
        n = lambda: rng.gauss(0.0, 0.002)
        grid = [i * 0.03 for i in range(40)]
        cls.points = ([(x + n(), y + n(), n()) for x in grid for y in grid] +
                      [(x + n(), n(), z + n()) for x in grid for z in grid[:30]] +
                      [(n(), y + n(), z + n()) for y in grid for z in grid[:30]])
        cls.payload = draco_encode(cls.points, cls.tmp.name)
        cls.admin.CreateMap(pb["admin"].CreateMapRequest(map_id="contract", description="py"))

    @classmethod
    def tearDownClass(cls):
        cls.channel.close()
        code = cls.server.stop()
        assert code == 0, "hybridmapd exit code %d after SIGTERM" % code
        cls.tmp.cleanup()

    # -- helpers -------------------------------------------------------------------------------
    def upload(self, seq, session="py.session", map_id="contract", payload=None, mutate=None,
               chunks=None):
        payload = self.payload if payload is None else payload
        version = "%d.%d" % (payload[5], payload[6]) if payload[:5] == b"DRACO" else "2.2"
        header = pb["ingest"].ScanHeader(
            map_id=map_id, robot_id="pyrobot", session_id=session, seq=seq, stamp_ns=seq * 100_000_000,
            odom_pose=pb["types"].Pose(translation=pb["types"].Vector3(x=1.0, y=2.0, z=0.0),
                                       rotation=pb["types"].Quaternion(w=1.0)),
            extrinsic=pb["types"].Pose(translation=pb["types"].Vector3(x=-0.77, z=1.4),
                                       rotation=pb["types"].Quaternion(w=1.0)),
            sensor_kind=pb["types"].SENSOR_KIND_TOF_CAMERA,
            encoding=pb["types"].PointCloudEncoding(codec="draco", codec_version=version,
                                                    point_count=len(self.points), quantization_bits=14),
            payload_bytes=len(payload), payload_crc32=zlib.crc32(payload))
        if mutate:
            mutate(header)
        if chunks is None:
            messages = [pb["ingest"].ScanUpload(header=header, chunk_index=0, chunk_count=1, data=payload)]
        else:
            messages = chunks(header, payload)
        return list(self.ingest.StreamScans(iter(messages), timeout=20))

    def expect_error(self, code, field, **kwargs):
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.upload(**kwargs)
        self.assertEqual(ctx.exception.code(), code, ctx.exception.details())
        self.assertIn(field, ctx.exception.details())

    def stored_rows(self):
        con = sqlite3.connect("file:%s?mode=ro" % self.db, uri=True)
        try:
            return con.execute("SELECT COUNT(*) FROM scans").fetchone()[0]
        finally:
            con.close()

    # -- tests ---------------------------------------------------------------------------------
    def test_01_upload_and_map_info(self):
        acks = self.upload(1)
        # RECEIVED after the commit, then (the stream was half-closed) the registration result:
        # the first scan of a map defines it, so it is REGISTERED at its odometry pose.
        self.assertEqual(len(acks), 2, acks)
        self.assertEqual(acks[0].state, pb["ingest"].SCAN_STATE_RECEIVED)
        self.assertEqual(acks[0].seq, 1)
        self.assertFalse(acks[0].duplicate)
        self.assertGreater(acks[0].scan_id, 0)
        self.assertEqual(acks[1].state, pb["ingest"].SCAN_STATE_REGISTERED, acks[1].reason)
        # ... and says how it was placed.
        self.assertEqual(acks[1].reason, "first scan: defines the map at its guess")
        self.assertEqual(acks[1].scan_id, acks[0].scan_id)
        self.assertGreaterEqual(acks[1].version, 1)
        self.assertAlmostEqual(acks[1].corrected_pose.translation.x, 1.0, delta=0.01)
        self.assertAlmostEqual(acks[1].corrected_pose.translation.y, 2.0, delta=0.01)
        info = self.admin.GetMapInfo(pb["admin"].GetMapInfoRequest(map_id="contract"))
        self.assertEqual(info.scans, 1)
        self.assertEqual(info.robots, 1)
        self.assertEqual(info.sessions, 1)
        self.assertEqual(info.bytes, len(self.payload))
        self.assertEqual(info.points, len(self.points))
        self.assertEqual(list(info.robot_ids), ["pyrobot"])
        state = self.ingest.GetSessionState(
            pb["ingest"].GetSessionStateRequest(map_id="contract", session_id="py.session"))
        self.assertTrue(state.exists)
        self.assertEqual(state.last_seq, 1)
        self.assertEqual(state.robot_id, "pyrobot")

    def test_02_duplicate_is_acknowledged_and_stored_once(self):
        before = self.stored_rows()
        acks = self.upload(1)
        self.assertEqual(len(acks), 1, "a duplicate gets no second registration ack")
        self.assertTrue(acks[0].duplicate)
        self.assertEqual(self.stored_rows(), before)

    def test_03_chunked_upload(self):
        def chunks(header, payload):
            n = 4
            size = (len(payload) + n - 1) // n
            out = []
            for i in range(n):
                m = pb["ingest"].ScanUpload(chunk_index=i, chunk_count=n, data=payload[i * size:(i + 1) * size])
                if i == 0:
                    m.header.CopyFrom(header)
                out.append(m)
            return out
        acks = self.upload(2, chunks=chunks)
        self.assertEqual([a.seq for a in acks], [2, 2])
        self.assertEqual(acks[0].state, pb["ingest"].SCAN_STATE_RECEIVED)
        self.assertIn(acks[1].state, (pb["ingest"].SCAN_STATE_REGISTERED,
                                      pb["ingest"].SCAN_STATE_UNREGISTERED))

    def test_04_errors_and_nothing_stored(self):
        SC = self.grpc.StatusCode
        before = self.stored_rows()
        self.expect_error(SC.NOT_FOUND, "nosuchmap", seq=10, map_id="nosuchmap")
        self.expect_error(SC.INVALID_ARGUMENT, "payload_bytes", seq=10, payload=b"")  # empty
        self.expect_error(SC.INVALID_ARGUMENT, "data", seq=10, payload=self.payload[: len(self.payload) // 2],
                          mutate=None)
        rnd = bytes(random.Random(3).getrandbits(8) for _ in range(4000))
        self.expect_error(SC.INVALID_ARGUMENT, "data", seq=10, payload=rnd)
        self.expect_error(SC.RESOURCE_EXHAUSTED, "point_count", seq=10,
                          mutate=lambda h: setattr(h.encoding, "point_count", 50_000_000))
        self.expect_error(SC.INVALID_ARGUMENT, "odom_pose.translation", seq=10,
                          mutate=lambda h: setattr(h.odom_pose.translation, "x", float("nan")))
        self.expect_error(SC.INVALID_ARGUMENT, "odom_pose.translation", seq=10,
                          mutate=lambda h: setattr(h.odom_pose.translation, "y", float("inf")))
        self.expect_error(SC.INVALID_ARGUMENT, "odom_pose.rotation", seq=10,
                          mutate=lambda h: setattr(h.odom_pose.rotation, "w", 1.2))
        self.expect_error(SC.INVALID_ARGUMENT, "header.sensor_kind 6 is not a known SensorKind",
                          seq=10, mutate=lambda h: setattr(h, "sensor_kind", 6))

        def bad_chunks(header, payload):
            first = pb["ingest"].ScanUpload(header=header, chunk_index=0, chunk_count=3, data=payload[:100])
            third = pb["ingest"].ScanUpload(chunk_index=2, chunk_count=3, data=payload[100:])
            return [first, third]
        self.expect_error(SC.INVALID_ARGUMENT, "chunk_index", seq=10, chunks=bad_chunks)

        def short_chunks(header, payload):
            return [pb["ingest"].ScanUpload(header=header, chunk_index=0, chunk_count=2, data=payload[:100])]
        self.expect_error(SC.INVALID_ARGUMENT, "chunks do not add up", seq=10, chunks=short_chunks)

        def oversized(header, payload):
            return [pb["ingest"].ScanUpload(header=header, chunk_index=0, chunk_count=1,
                                            data=b"\0" * (5 << 20))]
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.upload(10, chunks=oversized)
        self.assertEqual(ctx.exception.code(), SC.RESOURCE_EXHAUSTED)
        self.assertEqual(self.stored_rows(), before, "a refused scan was stored")
        # The server keeps serving.
        self.assertEqual(self.upload(3)[0].seq, 3)

    def test_05_admin_errors(self):
        SC = self.grpc.StatusCode
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.admin.CreateMap(pb["admin"].CreateMapRequest(map_id="contract"))
        self.assertEqual(ctx.exception.code(), SC.ALREADY_EXISTS)
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.admin.CreateMap(pb["admin"].CreateMapRequest(map_id="bad name!"))
        self.assertEqual(ctx.exception.code(), SC.INVALID_ARGUMENT)
        self.assertIn("map_id", ctx.exception.details())
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.admin.GetMapInfo(pb["admin"].GetMapInfoRequest(map_id="unknown"))
        self.assertEqual(ctx.exception.code(), SC.NOT_FOUND)
        names = [m.map_id for m in self.admin.ListMaps(pb["admin"].ListMapsRequest()).maps]
        self.assertIn("contract", names)

    def test_06_health_and_reflection(self):
        """Standard gRPC health checking and server reflection answer (raw calls: Debian's
        python3-grpcio ships neither grpc_health nor grpc_reflection)."""
        # grpc.health.v1.HealthCheckRequest{service=""} is the empty message; the response's
        # field 1 is the enum status, SERVING = 1, encoded as the bytes 0x08 0x01.
        call = self.channel.unary_unary("/grpc.health.v1.Health/Check",
                                        request_serializer=lambda x: x,
                                        response_deserializer=lambda x: x)
        self.assertEqual(call(b"", timeout=5), b"\x08\x01")
        # ServerReflectionRequest{list_services: ""}: field 7, length-delimited, empty.
        refl = self.channel.stream_stream(
            "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
            request_serializer=lambda x: x, response_deserializer=lambda x: x)
        answer = b"".join(refl(iter([b"\x3a\x00"]), timeout=5))
        self.assertIn(b"hybridmap.v1.Ingest", answer)
        self.assertIn(b"hybridmap.v1.Admin", answer)



    def test_08_planar_laser_scan_is_stored_registered_and_adds_no_tiles(self):
        Q = pb["query"]
        query = pb["query_grpc"].QueryStub(self.channel)
        def tiles():
            listed = query.ListTiles(Q.ListTilesRequest(map_id="contract"))
            return listed.version, [(t.key.ix, t.key.iy, t.key.iz, t.content_hash) for t in listed.tiles]
        version_before, tiles_before = tiles()
        acks = self.upload(1, session="py.laser",
                           mutate=lambda h: setattr(h, "sensor_kind", pb["types"].SENSOR_KIND_LIDAR_2D_PLANAR))
        self.assertEqual(acks[0].state, pb["ingest"].SCAN_STATE_RECEIVED)
        self.assertEqual(len(acks), 2, acks)
        self.assertIn(acks[1].state, (pb["ingest"].SCAN_STATE_REGISTERED, pb["ingest"].SCAN_STATE_UNREGISTERED))
        version_after, tiles_after = tiles()
        self.assertEqual(version_after, version_before + 1, "its result is committed as a version")
        self.assertEqual(tiles_after, tiles_before, "a planar laser's returns are not tile points")
        trajectory = query.GetTrajectory(Q.GetTrajectoryRequest(map_id="contract", session_id="py.laser"))
        self.assertEqual(len(trajectory.poses), 1)
        self.assertEqual(trajectory.poses[0].sensor_kind, pb["types"].SENSOR_KIND_LIDAR_2D_PLANAR)
        self.assertEqual(trajectory.poses[0].state, acks[1].state)

    def test_07_compaction_folds_history(self):
        SC = self.grpc.StatusCode
        A = pb["admin"]
        for bad in (A.CompactMapRequest(map_id="contract"),
                    A.CompactMapRequest(map_id="contract", keep_from_version=1, keep_last=1)):
            with self.assertRaises(self.grpc.RpcError) as ctx:
                self.admin.CompactMap(bad)
            self.assertEqual(ctx.exception.code(), SC.INVALID_ARGUMENT)
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.admin.CompactMap(A.CompactMapRequest(map_id="unknown", keep_last=1))
        self.assertEqual(ctx.exception.code(), SC.NOT_FOUND)
        info = self.admin.GetMapInfo(A.GetMapInfoRequest(map_id="contract"))
        self.assertGreaterEqual(info.version, 2, "every processed scan commits a version")
        with self.assertRaises(self.grpc.RpcError) as ctx:
            self.admin.CompactMap(A.CompactMapRequest(map_id="contract",
                                                      keep_from_version=info.version + 1))
        self.assertEqual(ctx.exception.code(), SC.OUT_OF_RANGE)
        Q = pb["query"]
        query = pb["query_grpc"].QueryStub(self.channel)
        before = query.ListTiles(Q.ListTilesRequest(map_id="contract", version=info.version))
        result = self.admin.CompactMap(A.CompactMapRequest(map_id="contract", keep_last=1))
        self.assertEqual(result.oldest_version, info.version)
        self.assertGreaterEqual(result.versions_deleted, 1)
        with self.assertRaises(self.grpc.RpcError) as ctx:
            query.ListTiles(Q.ListTilesRequest(map_id="contract", version=info.version - 1))
        self.assertEqual(ctx.exception.code(), SC.OUT_OF_RANGE)
        after = query.ListTiles(Q.ListTilesRequest(map_id="contract", version=info.version))
        self.assertEqual(before, after, "a kept version reads the same after compaction")
        self.assertEqual(self.admin.GetMapInfo(A.GetMapInfoRequest(map_id="contract")).oldest_version,
                         info.version)


class QueryContractTest(unittest.TestCase):
    """Query and the map settings of Admin, on maps without versions: every error code, and
    version 0 of an empty map (latest = 0) answering an empty tile list at version 0."""

    @classmethod
    def setUpClass(cls):
        import grpc
        cls.grpc = grpc
        cls.tmp = tempfile.TemporaryDirectory()
        generate_stubs(ARGS.proto_dir, os.path.join(cls.tmp.name, "gen"))
        from hybridmap.v1 import query_pb2, query_pb2_grpc
        cls.q = query_pb2
        cls.server = Server(ARGS.server_bin, os.path.join(cls.tmp.name, "query.sqlite"), cls.tmp.name)
        cls.channel = grpc.insecure_channel(cls.server.address)
        grpc.channel_ready_future(cls.channel).result(timeout=10)
        cls.admin = pb["admin_grpc"].AdminStub(cls.channel)
        cls.query = query_pb2_grpc.QueryStub(cls.channel)
        cls.admin.CreateMap(pb["admin"].CreateMapRequest(map_id="fresh"))

    @classmethod
    def tearDownClass(cls):
        cls.channel.close()
        code = cls.server.stop()
        assert code == 0, "hybridmapd exit code %d after SIGTERM" % code
        cls.tmp.cleanup()

    def box(self, lo, hi):
        V = pb["types"].Vector3
        return self.q.BoundingBox(min=V(x=lo[0], y=lo[1], z=lo[2]), max=V(x=hi[0], y=hi[1], z=hi[2]))

    def expect(self, code, field, call, request):
        with self.assertRaises(self.grpc.RpcError) as ctx:
            answer = call(request, timeout=10)
            if not hasattr(answer, "ListFields"):  # a server stream: read it
                list(answer)
        self.assertEqual(ctx.exception.code(), code, ctx.exception.details())
        self.assertIn(field, ctx.exception.details())

    def test_01_list_tiles_of_an_empty_map(self):
        answer = self.query.ListTiles(self.q.ListTilesRequest(map_id="fresh"), timeout=10)
        self.assertEqual(answer.map_id, "fresh")
        self.assertEqual(answer.version, 0)  # version 0 = latest = 0: the empty map
        self.assertEqual(len(answer.tiles), 0)
        self.assertEqual(answer.tile_edge_m, 8.0)
        self.assertAlmostEqual(answer.voxel_leaf_m, 0.02)
        boxed = self.query.ListTiles(self.q.ListTilesRequest(
            map_id="fresh", layer="points", lod=3, bbox=self.box((-1e300, -5, 0), (1e300, 5, 0))),
            timeout=10)
        self.assertEqual(len(boxed.tiles), 0)

    def test_02_list_tiles_errors(self):
        SC = self.grpc.StatusCode
        R = self.q.ListTilesRequest
        call = self.query.ListTiles
        self.expect(SC.NOT_FOUND, "nosuchmap", call, R(map_id="nosuchmap"))
        self.expect(SC.OUT_OF_RANGE, "version 5", call, R(map_id="fresh", version=5))
        self.expect(SC.INVALID_ARGUMENT, "version", call, R(map_id="fresh", version=-1))
        self.expect(SC.INVALID_ARGUMENT, "layer", call, R(map_id="fresh", layer="lasagna"))
        self.expect(SC.INVALID_ARGUMENT, "lod 9", call, R(map_id="fresh", lod=9))
        self.expect(SC.INVALID_ARGUMENT, "bbox", call,
                    R(map_id="fresh", bbox=self.box((0, 0, 5), (1, 1, 1))))
        self.expect(SC.INVALID_ARGUMENT, "bbox.min.x", call,
                    R(map_id="fresh", bbox=self.box((float("nan"), 0, 0), (1, 1, 1))))
        self.expect(SC.INVALID_ARGUMENT, "bbox.max.y", call,
                    R(map_id="fresh", bbox=self.box((0, 0, 0), (1, float("inf"), 1))))
        self.expect(SC.INVALID_ARGUMENT, "map_id", call, R(map_id="bad name!"))

    def test_03_get_tile_errors(self):
        SC = self.grpc.StatusCode
        R = self.q.GetTileRequest
        K = self.q.TileKey
        call = self.query.GetTile
        self.expect(SC.NOT_FOUND, "does not exist at version 0", call,
                    R(map_id="fresh", key=K(layer="points", lod=0, ix=0, iy=0, iz=0)))
        self.expect(SC.NOT_FOUND, "nosuchmap", call, R(map_id="nosuchmap", key=K(layer="points")))
        self.expect(SC.OUT_OF_RANGE, "version 5", call,
                    R(map_id="fresh", key=K(layer="points"), version=5))
        self.expect(SC.INVALID_ARGUMENT, "key.lod 9", call, R(map_id="fresh", key=K(layer="points", lod=9)))
        self.expect(SC.INVALID_ARGUMENT, "key.layer", call, R(map_id="fresh", key=K(layer="lasagna")))
        self.expect(SC.INVALID_ARGUMENT, "key", call, R(map_id="fresh"))

    def test_04_trajectory_of_an_empty_map_and_errors(self):
        SC = self.grpc.StatusCode
        R = self.q.GetTrajectoryRequest
        answer = self.query.GetTrajectory(R(map_id="fresh"), timeout=10)
        self.assertEqual(answer.version, 0)
        self.assertEqual(len(answer.poses), 0)
        self.expect(SC.NOT_FOUND, "nosuchmap", self.query.GetTrajectory, R(map_id="nosuchmap"))
        self.expect(SC.OUT_OF_RANGE, "version 5", self.query.GetTrajectory, R(map_id="fresh", version=5))
        self.expect(SC.INVALID_ARGUMENT, "session_id", self.query.GetTrajectory,
                    R(map_id="fresh", session_id="bad session!"))
        self.expect(SC.INVALID_ARGUMENT, "robot_id", self.query.GetTrajectory,
                    R(map_id="fresh", robot_id="bad robot!"))

    def test_05_map_settings(self):
        SC = self.grpc.StatusCode
        C = pb["admin"].CreateMapRequest
        self.admin.CreateMap(C(map_id="tuned", registration_method="gicp", tile_edge_m=4.0,
                               voxel_leaf_m=0.05), timeout=10)
        info = self.admin.GetMapInfo(pb["admin"].GetMapInfoRequest(map_id="tuned"), timeout=10)
        self.assertEqual(info.registration_method, "gicp")
        self.assertEqual(info.tile_edge_m, 4.0)
        self.assertEqual(info.voxel_leaf_m, 0.05)
        self.assertEqual((info.version, info.oldest_version), (0, 0))
        self.assertEqual((info.registered, info.unregistered, info.pending), (0, 0, 0))
        tiles = self.query.ListTiles(self.q.ListTilesRequest(map_id="tuned"), timeout=10)
        self.assertEqual((tiles.tile_edge_m, tiles.voxel_leaf_m), (4.0, 0.05))
        info = self.admin.GetMapInfo(pb["admin"].GetMapInfoRequest(map_id="fresh"), timeout=10)
        self.assertEqual((info.registration_method, info.tile_edge_m, info.voxel_leaf_m),
                         ("ndt", 8.0, 0.02))
        for request, field in ((C(map_id="m1", registration_method="sift"), "registration_method"),
                               (C(map_id="m2", tile_edge_m=0.5), "tile_edge_m"),
                               (C(map_id="m3", tile_edge_m=65), "tile_edge_m"),
                               (C(map_id="m4", voxel_leaf_m=0.001), "voxel_leaf_m"),
                               (C(map_id="m5", voxel_leaf_m=float("nan")), "voxel_leaf_m")):
            self.expect(SC.INVALID_ARGUMENT, field, self.admin.CreateMap, request)
        names = [m.map_id for m in self.admin.ListMaps(pb["admin"].ListMapsRequest()).maps]
        self.assertNotIn("m1", names)

    def test_06_uploaded_scan_is_in_the_trajectory(self):
        """A stored scan is listed: pending (RECEIVED, pose = odometry) or with its result."""
        self.admin.CreateMap(pb["admin"].CreateMapRequest(map_id="traj"), timeout=10)
        rng = random.Random(9)
        points = [(rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(0, 3)) for _ in range(2000)]
        payload = draco_encode(points, self.tmp.name)
        header = pb["ingest"].ScanHeader(
            map_id="traj", robot_id="pyrobot", session_id="py.traj", seq=1, stamp_ns=123_000_000_000,
            odom_pose=pb["types"].Pose(translation=pb["types"].Vector3(x=1.5, y=-0.5),
                                       rotation=pb["types"].Quaternion(w=1.0)),
            sensor_kind=pb["types"].SENSOR_KIND_TOF_CAMERA,
            encoding=pb["types"].PointCloudEncoding(
                codec="draco", codec_version="%d.%d" % (payload[5], payload[6]),
                point_count=len(points), quantization_bits=14),
            payload_bytes=len(payload), payload_crc32=zlib.crc32(payload))
        ingest = pb["ingest_grpc"].IngestStub(self.channel)
        acks = list(ingest.StreamScans(iter([pb["ingest"].ScanUpload(
            header=header, chunk_index=0, chunk_count=1, data=payload)]), timeout=60))
        self.assertEqual(acks[0].state, pb["ingest"].SCAN_STATE_RECEIVED)
        answer = self.query.GetTrajectory(self.q.GetTrajectoryRequest(map_id="traj"), timeout=10)
        self.assertEqual(len(answer.poses), 1)
        pose = answer.poses[0]
        self.assertEqual((pose.session_id, pose.robot_id, pose.seq, pose.stamp_ns),
                         ("py.traj", "pyrobot", 1, 123_000_000_000))
        self.assertAlmostEqual(pose.odom_pose.translation.x, 1.5)
        S = pb["ingest"]
        self.assertIn(pose.state, (S.SCAN_STATE_RECEIVED, S.SCAN_STATE_REGISTERED, S.SCAN_STATE_UNREGISTERED))
        if pose.state == S.SCAN_STATE_RECEIVED:
            self.assertEqual(pose.version, 0)
            self.assertAlmostEqual(pose.pose.translation.x, 1.5)
        filtered = self.query.GetTrajectory(self.q.GetTrajectoryRequest(map_id="traj", robot_id="other"),
                                            timeout=10)
        self.assertEqual(len(filtered.poses), 0)
        self.expect(self.grpc.StatusCode.NOT_FOUND, "", self.query.GetTrajectory,
                    self.q.GetTrajectoryRequest(map_id="traj", session_id="no.such.session"))


class AccessContractTest(unittest.TestCase):
    """Who may do what (docs/security.md), from a second language: a server with an admin token
    answers every RPC by the role table, health checking stays open and reflection needs a
    token."""

    ADMIN = "contract-admin-token-0123456789"
    @classmethod
    def setUpClass(cls):
        import grpc
        cls.grpc = grpc
        cls.tmp = tempfile.TemporaryDirectory()
        generate_stubs(ARGS.proto_dir, os.path.join(cls.tmp.name, "gen"))
        config = os.path.join(cls.tmp.name, "hybridmapd.yaml")
        with open(config, "w") as f:
            f.write("audit_refusals_per_second: 100000\n")
        env = dict(os.environ, HYBRIDMAP_ADMIN_TOKEN=cls.ADMIN)
        cls.server = Server(ARGS.server_bin, os.path.join(cls.tmp.name, "access.sqlite"),
                            cls.tmp.name, ["--hybrid-pass", "off", "--config", config], env)
        cls.channel = grpc.insecure_channel(cls.server.address)
        grpc.channel_ready_future(cls.channel).result(timeout=10)
        cls.stubs = {"Admin": pb["admin_grpc"].AdminStub(cls.channel),
                     "Ingest": pb["ingest_grpc"].IngestStub(cls.channel),
                     "Query": pb["query_grpc"].QueryStub(cls.channel),
                     "Access": pb["access_grpc"].AccessStub(cls.channel)}
        A = pb["admin"]
        for name in ("lab", "depot"):
            cls.call("Admin", "CreateMap", A.CreateMapRequest(map_id=name), cls.ADMIN)
        make = lambda **kw: cls.call("Access", "CreateToken", pb["access"].CreateTokenRequest(**kw),
                                     cls.ADMIN).token
        cls.tokens = {"none": "", "bad": "hm_0123456789abcdef_" + "a" * 64}
        cls.tokens["robot"] = make(role="robot", robot_id="r1", maps=["lab"])
        cls.tokens["operator"] = make(role="operator", maps=["lab"])
        cls.tokens["admin"] = make(role="admin")
        cls.tokens["expired"] = make(role="admin", expires_in_s=1)
        cls.tokens["revoked"] = make(role="admin")
        cls.call("Access", "RevokeToken",
                 pb["access"].RevokeTokenRequest(token_id=cls.tokens["revoked"][3:19]), cls.ADMIN)
        time.sleep(1.1)

    @classmethod
    def tearDownClass(cls):
        cls.channel.close()
        code = cls.server.stop()
        assert code == 0, "hybridmapd exit code %d after SIGTERM" % code
        cls.tmp.cleanup()

    @classmethod
    def call(cls, service, method, request, token, streamed=False, timeout=10):
        metadata = (("authorization", "Bearer " + token),) if token else ()
        rpc = getattr(cls.stubs[service], method)
        if streamed:
            return list(rpc(request, metadata=metadata, timeout=timeout))
        return rpc(request, metadata=metadata, timeout=timeout)

    def code_of(self, *args, **kwargs):
        try:
            self.call(*args, **kwargs)
            return self.grpc.StatusCode.OK
        except self.grpc.RpcError as e:
            return e.code()

    def rows(self):
        A, Q, I, X = pb["admin"], pb["query"], pb["ingest"], pb["access"]
        SC = self.grpc.StatusCode
        key = Q.TileKey(layer="points")
        R, O, D = "robot", "operator", "admin"
        # (service, method, roles, scoped, request for a map, streamed, answer when allowed)
        return [
            ("Admin", "GetMapInfo", {R, O, D}, True, lambda m: A.GetMapInfoRequest(map_id=m), False, SC.OK),
            ("Admin", "ListMaps", {R, O, D}, False, lambda m: A.ListMapsRequest(), False, SC.OK),
            ("Admin", "CompactMap", {D}, True, lambda m: A.CompactMapRequest(map_id=m, keep_last=1), False, SC.OK),
            ("Admin", "RebuildHybrid", {D}, True, lambda m: A.RebuildHybridRequest(map_id=m), False,
             SC.FAILED_PRECONDITION),
            ("Admin", "ListModels", {R, O, D}, True, lambda m: A.ListModelsRequest(map_id=m), False, SC.OK),
            # An unknown map: an admin's deletion runs and finds nothing to delete.
            ("Admin", "DeleteMap", {D}, True, lambda m: A.DeleteMapRequest(map_id="gone", force=True), False,
             SC.NOT_FOUND),
            ("Admin", "ListSessions", {O, D}, True, lambda m: A.ListSessionsRequest(map_id=m), False, SC.OK),
            ("Ingest", "GetSessionState", {R, D}, True,
             lambda m: I.GetSessionStateRequest(map_id=m, session_id="s1"), False, SC.OK),
            ("Query", "ListTiles", {R, O, D}, True, lambda m: Q.ListTilesRequest(map_id=m), False, SC.OK),
            ("Query", "GetTiles", {R, O, D}, True, lambda m: Q.GetTilesRequest(map_id=m, keys=[key]), True,
             SC.NOT_FOUND),
            ("Query", "QueryRegion", {R, O, D}, True, lambda m: Q.QueryRegionRequest(map_id=m), True, SC.OK),
            ("Query", "GetTrajectoryStream", {R, O, D}, True, lambda m: Q.GetTrajectoryRequest(map_id=m),
             True, SC.OK),
            # An allowed Localize without a scan is refused by its checks (encoding.codec).
            ("Query", "Localize", {R, O, D}, True, lambda m: Q.LocalizeRequest(map_id=m), False,
             SC.INVALID_ARGUMENT),
            ("Access", "ListTokens", {D}, False, lambda m: X.ListTokensRequest(), False, SC.OK),
            ("Access", "ListAudit", {D}, False, lambda m: X.ListAuditRequest(), False, SC.OK),
        ]

    def test_01_role_matrix(self):
        SC = self.grpc.StatusCode
        for service, method, roles, scoped, request, streamed, allowed in self.rows():
            for who, token in self.tokens.items():
                for map_id in ("lab", "depot"):
                    if who in ("none", "bad", "expired", "revoked"):
                        want = SC.UNAUTHENTICATED
                    elif who not in roles:
                        want = SC.PERMISSION_DENIED
                    elif scoped and who != "admin" and map_id != "lab":
                        want = SC.PERMISSION_DENIED
                    else:
                        want = allowed
                    got = self.code_of(service, method, request(map_id), token, streamed=streamed)
                    self.assertEqual(got, want, "%s/%s as %s on %s" % (service, method, who, map_id))

    def test_02_a_robot_uploads_only_as_itself_and_nothing_refused_is_stored(self):
        SC = self.grpc.StatusCode
        I, T = pb["ingest"], pb["types"]
        def upload(robot, map_id, token):
            header = I.ScanHeader(map_id=map_id, robot_id=robot, session_id=robot + ".s", seq=1,
                                  odom_pose=T.Pose(rotation=T.Quaternion(w=1.0)), payload_bytes=0)
            messages = [I.ScanUpload(header=header, chunk_index=0, chunk_count=1)]
            return self.code_of("Ingest", "StreamScans", iter(messages), token, streamed=True)
        robot = self.tokens["robot"]
        self.assertEqual(upload("r2", "lab", robot), SC.PERMISSION_DENIED)
        self.assertEqual(upload("r1", "depot", robot), SC.PERMISSION_DENIED)
        self.assertEqual(upload("r1", "lab", self.tokens["operator"]), SC.PERMISSION_DENIED)
        self.assertEqual(upload("r1", "lab", ""), SC.UNAUTHENTICATED)
        # Allowed, it reaches intake, which refuses the empty payload: nothing stored either way.
        self.assertEqual(upload("r1", "lab", robot), SC.INVALID_ARGUMENT)
        for map_id in ("lab", "depot"):
            info = self.call("Admin", "GetMapInfo", pb["admin"].GetMapInfoRequest(map_id=map_id), self.ADMIN)
            self.assertEqual((info.scans, info.sessions), (0, 0), map_id)

    def test_03_health_is_open_and_reflection_needs_a_token(self):
        health = self.channel.unary_unary("/grpc.health.v1.Health/Check",
                                          request_serializer=lambda x: x,
                                          response_deserializer=lambda x: x)
        self.assertEqual(health(b"", timeout=5), b"\x08\x01")
        refl = self.channel.stream_stream(
            "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
            request_serializer=lambda x: x, response_deserializer=lambda x: x)
        got = []
        with self.assertRaises(self.grpc.RpcError) as ctx:
            for message in refl(iter([b"\x3a\x00"]), timeout=5):
                got.append(message)
        self.assertEqual(ctx.exception.code(), self.grpc.StatusCode.UNAUTHENTICATED)
        self.assertNotIn(b"hybridmap.v1", b"".join(got), "nothing of the API leaks")
        answer = b"".join(refl(iter([b"\x3a\x00"]), timeout=5,
                               metadata=(("authorization", "Bearer " + self.tokens["operator"]),)))
        self.assertIn(b"hybridmap.v1.Access", answer)


def main():
    global ARGS
    parser = argparse.ArgumentParser()
    parser.add_argument("--server-bin", required=True)
    parser.add_argument("--proto-dir", required=True)
    ARGS, rest = parser.parse_known_args()
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


if __name__ == "__main__":
    main()
