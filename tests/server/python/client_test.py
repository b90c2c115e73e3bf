#!/usr/bin/python3
"""An independent client of hbrb_server: stubs generated from hbrb.proto with
grpcio-tools, a vocabulary written in the ORB-SLAM text format by this script,
and transforms checked against a bag-of-words computed here in Python.

Exit codes: 0 pass, 1 fail, 77 skipped (grpcio or grpcio-tools missing).
"""
import argparse
import math
import os
import random
import re
import signal
import subprocess
import sys
import tempfile

try:
    import grpc
    from grpc_tools import protoc
except ImportError as error:  # pragma: no cover
    print(f"SKIP: {error} (install python3-grpcio and python3-grpc-tools)")
    sys.exit(77)


def generate_stubs(proto_dir, out_dir):
    # The well-known types (google/protobuf/wrappers.proto) ship with grpc_tools.
    well_known = os.path.join(os.path.dirname(protoc.__file__), "_proto")
    args = ["protoc", f"-I{proto_dir}", f"-I{well_known}", f"--python_out={out_dir}",
            f"--grpc_python_out={out_dir}",
            os.path.join(proto_dir, "hbrb", "v1", "hbrb.proto")]
    if protoc.main(args) != 0:
        raise RuntimeError("protoc failed on hbrb.proto")
    for package in ("hbrb", os.path.join("hbrb", "v1")):
        open(os.path.join(out_dir, package, "__init__.py"), "a").close()
    sys.path.insert(0, out_dir)


class Tree:
    """A full random k-ary tree of depth L in DBoW2 numbering."""

    def __init__(self, k, depth, rng):
        self.k, self.depth = k, depth
        self.nodes = []  # (parent, is_leaf, descriptor bytes, weight), node id = index + 1
        self.children = {0: []}
        self.word_of = {}
        frontier = [(0, 0)]
        while frontier:
            parent, level = frontier.pop(0)
            ids = []
            for _ in range(k):
                leaf = level + 1 == depth
                descriptor = bytes(rng.getrandbits(8) for _ in range(32))
                weight = round(rng.uniform(0.1, 3.0), 6) if leaf else 0.0
                self.nodes.append((parent, leaf, descriptor, weight))
                node_id = len(self.nodes)
                ids.append(node_id)
                self.children[node_id] = []
            self.children[parent] = ids
            if level + 1 < depth:
                frontier.extend((node_id, level + 1) for node_id in ids)
        for node_id, (_, leaf, _, _) in enumerate(self.nodes, start=1):
            if leaf:
                self.word_of[node_id] = len(self.word_of)

    def write_orbslam_text(self, path):
        with open(path, "w") as out:
            out.write(f"{self.k} {self.depth}  0 0\n")
            for parent, leaf, descriptor, weight in self.nodes:
                out.write(f"{parent} {int(leaf)} {' '.join(str(b) for b in descriptor)} {weight}\n")

    def quantize(self, descriptor):
        node = 0
        while self.children[node]:
            best, best_distance = None, 257
            for child in self.children[node]:
                child_descriptor = self.nodes[child - 1][2]
                distance = sum(bin(a ^ b).count("1") for a, b in zip(descriptor, child_descriptor))
                if distance < best_distance:
                    best, best_distance = child, distance
            node = best
        return self.word_of[node], self.nodes[node - 1][3]

    def transform(self, packed):
        """TF-IDF accumulation and L1 normalisation (DBoW2 semantics)."""
        bow = {}
        for i in range(0, len(packed), 32):
            word, weight = self.quantize(packed[i:i + 32])
            if weight > 0:
                bow[word] = bow.get(word, 0.0) + weight
        norm = sum(abs(v) for v in bow.values())
        return {w: v / norm for w, v in sorted(bow.items())} if norm > 0 else {}


def start_server(binary, vocab):
    process = subprocess.Popen([binary, "--vocab", vocab, "--listen", "127.0.0.1:0"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for line in process.stdout:
        match = re.search(r"listening on .*\(port (\d+)\)", line)
        if match:
            return process, int(match.group(1))
    process.wait()
    raise RuntimeError(f"hbrb_server exited with {process.returncode} before listening")


def check(condition, what):
    if not condition:
        raise AssertionError(what)


def check_detect_loop(hbrb_pb2, databases, images):
    """DetectLoop with options in wrapper types: set fields override the defaults."""
    from google.protobuf import wrappers_pb2

    databases.CreateDatabase(hbrb_pb2.CreateDatabaseRequest(name="py-loops"), timeout=10)
    options = hbrb_pb2.LoopOptions(
        recent_exclusion=wrappers_pb2.UInt64Value(value=0),
        temporal_consistency=wrappers_pb2.Int32Value(value=1),
        verify_geometry=wrappers_pb2.BoolValue(value=False))
    statuses = []
    for i, image in enumerate(images):
        frame = hbrb_pb2.Frame(descriptors=image, timestamp=wrappers_pb2.DoubleValue(value=i))
        response = databases.DetectLoop(
            hbrb_pb2.DetectLoopRequest(database="py-loops", frame=frame, options=options),
            timeout=10)
        check(response.added and response.query_entry_id == i, f"frame {i} added as {i}")
        statuses.append(response.status)
    check(statuses[0] == hbrb_pb2.LOOP_STATUS_TOO_EARLY, f"first status {statuses[0]}")
    again = databases.DetectLoop(
        hbrb_pb2.DetectLoopRequest(database="py-loops", frame=hbrb_pb2.Frame(descriptors=images[2]),
                                   query_only=True, options=options), timeout=10)
    check(not again.added and again.query_entry_id == len(images), "query only adds nothing")
    check(again.status == hbrb_pb2.LOOP_STATUS_LOOP, f"repeated image status {again.status}")
    check(again.match_entry_id == 2 and again.top_entry_id.value == 2, "the image itself matches")
    check(again.match_timestamp.value == 2.0, "match time stamp")
    bad = hbrb_pb2.LoopOptions(geometry=hbrb_pb2.GeometryOptions(
        ratio=wrappers_pb2.DoubleValue(value=0)))
    try:
        databases.DetectLoop(hbrb_pb2.DetectLoopRequest(database="py-loops", options=bad),
                             timeout=10)
        check(False, "ratio 0 accepted")
    except grpc.RpcError as error:
        check(error.code() == grpc.StatusCode.INVALID_ARGUMENT, f"got {error.code()}")
        check("geometry.ratio" in error.details(), f"message {error.details()}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--server", required=True, help="hbrb_server executable")
    parser.add_argument("--proto-dir", required=True, help="folder holding hbrb/v1/hbrb.proto")
    parser.add_argument("--data-dir", default="", help="unused; shared data folder")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="hbrb-py-") as tmp:
        generate_stubs(args.proto_dir, tmp)
        from hbrb.v1 import hbrb_pb2, hbrb_pb2_grpc  # noqa: E402

        rng = random.Random(2024)
        tree = Tree(4, 3, rng)
        vocab = os.path.join(tmp, "voc.txt")
        tree.write_orbslam_text(vocab)

        process, port = start_server(args.server, vocab)
        try:
            channel = grpc.insecure_channel(f"127.0.0.1:{port}")
            vocabulary = hbrb_pb2_grpc.VocabularyServiceStub(channel)
            databases = hbrb_pb2_grpc.PlaceDatabaseServiceStub(channel)

            info = vocabulary.Info(hbrb_pb2.InfoRequest(), timeout=10)
            check(info.k == 4 and info.L == 3, f"Info k/L: {info.k}/{info.L}")
            check(info.num_words == 64, f"Info words: {info.num_words}")
            check(info.scoring == hbrb_pb2.SCORING_L1, "Info scoring")
            check(info.source_format == hbrb_pb2.VOCABULARY_FORMAT_ORBSLAM_TEXT, "Info format")

            images = [bytes(rng.getrandbits(8) for _ in range(32 * 200)) for _ in range(4)]
            for image in images:
                response = vocabulary.Transform(hbrb_pb2.TransformRequest(descriptors=image),
                                                timeout=10)
                expected = tree.transform(image)
                check(list(response.bow.words) == list(expected), "Transform words differ")
                for value, want in zip(response.bow.values, expected.values()):
                    check(math.isclose(value, want, rel_tol=1e-12), f"value {value} != {want}")
                check(response.vocabulary_checksum == info.checksum, "checksum differs")

            try:
                vocabulary.Transform(hbrb_pb2.TransformRequest(descriptors=b"x" * 33), timeout=10)
                check(False, "33 bytes accepted")
            except grpc.RpcError as error:
                check(error.code() == grpc.StatusCode.INVALID_ARGUMENT, f"got {error.code()}")

            databases.CreateDatabase(hbrb_pb2.CreateDatabaseRequest(name="py"), timeout=10)
            ids = [databases.AddEntry(hbrb_pb2.AddEntryRequest(database="py", descriptors=image,
                                                               metadata=f"img{i}".encode()),
                                      timeout=10).entry_id
                   for i, image in enumerate(images)]
            check(ids == [0, 1, 2, 3], f"entry ids {ids}")
            result = databases.Query(hbrb_pb2.QueryRequest(database="py", descriptors=images[2],
                                                           max_results=2, with_metadata=True),
                                     timeout=10)
            check(len(result.results) == 2, "query result count")
            check(result.results[0].entry_id == 2, "the image itself ranks first")
            check(math.isclose(result.results[0].score, 1.0, rel_tol=1e-9), "self score is 1")
            check(result.results[0].metadata == b"img2", "metadata returned")
            limited = databases.Query(hbrb_pb2.QueryRequest(database="py", descriptors=images[2],
                                                            max_id=2), timeout=10)
            check(all(r.entry_id < 2 for r in limited.results), "max_id is exclusive")
            try:
                databases.Query(hbrb_pb2.QueryRequest(database="nope", descriptors=images[0]),
                                timeout=10)
                check(False, "unknown database accepted")
            except grpc.RpcError as error:
                check(error.code() == grpc.StatusCode.NOT_FOUND, f"got {error.code()}")
            check_detect_loop(hbrb_pb2, databases, images)
            channel.close()
        finally:
            process.send_signal(signal.SIGTERM)
            code = process.wait(timeout=30)
        check(code == 0, f"hbrb_server exited with {code} after SIGTERM")
    print("python client: all checks passed")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except AssertionError as failure:
        print(f"FAIL: {failure}")
        sys.exit(1)
