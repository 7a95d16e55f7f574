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
    protos = [os.path.join("hybridmap", "v1", f) for f in ("types.proto", "ingest.proto", "admin.proto", "query.proto")]
    subprocess.run(
        ["protoc", f"--proto_path={proto_dir}", f"--python_out={out_dir}", f"--grpc_out={out_dir}",
         "--plugin=protoc-gen-grpc=/usr/bin/grpc_python_plugin", *protos],
        check=True)
    sys.path.insert(0, out_dir)
    from hybridmap.v1 import types_pb2, ingest_pb2, ingest_pb2_grpc, admin_pb2, admin_pb2_grpc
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
    def __init__(self, binary, db, workdir):
        self.port_file = os.path.join(workdir, "port")
        if os.path.exists(self.port_file):
            os.remove(self.port_file)
        self.proc = subprocess.Popen(
            [binary, "--listen", "127.0.0.1:0", "--db", db, "--port-file", self.port_file,
             "--log-level", "warn"])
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
        rng = random.Random(5)
        cls.points = [(rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(0, 3)) for _ in range(3000)]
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
        self.assertEqual(len(acks), 1)
        self.assertEqual(acks[0].state, pb["ingest"].SCAN_STATE_RECEIVED)
        self.assertEqual(acks[0].seq, 1)
        self.assertFalse(acks[0].duplicate)
        self.assertGreater(acks[0].scan_id, 0)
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
        self.assertEqual([a.seq for a in acks], [2])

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



def main():
    global ARGS
    parser = argparse.ArgumentParser()
    parser.add_argument("--server-bin", required=True)
    parser.add_argument("--proto-dir", required=True)
    ARGS, rest = parser.parse_known_args()
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


if __name__ == "__main__":
    main()
