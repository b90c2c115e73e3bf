#!/usr/bin/python3
"""Runs examples/python/hbrb_info.py as the README tells users to: stubs made by
`python3 -m grpc_tools.protoc` into a build folder, then the script against a
real hbrb_server process on loopback. Its output must name what the server
logged it serves, the server's access log must show the two calls, and its
metrics endpoint (--metrics-listen 127.0.0.1:0) must count them.

Exit codes: 0 pass, 1 fail, 77 skipped (grpcio or grpcio-tools missing).
"""
import argparse
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import urllib.request

try:
    import grpc  # noqa: F401
    import grpc_tools
except ImportError as error:  # pragma: no cover
    print(f"SKIP: {error} (/usr/bin/python3 needs python3-grpcio and python3-grpc-tools)")
    sys.exit(77)


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def write_vocabulary(path, k=3, depth=2, seed=5):
    """A full random tree in the ORB-SLAM text format (k^depth words)."""
    rng = random.Random(seed)
    lines = [f"{k} {depth}  0 0"]
    frontier, next_id = [(0, 0)], 1
    while frontier:
        parent, level = frontier.pop(0)
        for _ in range(k):
            leaf = level + 1 == depth
            descriptor = " ".join(str(rng.getrandbits(8)) for _ in range(32))
            weight = round(rng.uniform(0.1, 2.0), 6) if leaf else 0
            lines.append(f"{parent} {int(leaf)} {descriptor} {weight}")
            if not leaf:
                frontier.append((next_id, level + 1))
            next_id += 1
    with open(path, "w") as out:
        out.write("\n".join(lines) + "\n")
    return k ** depth


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--server", required=True, help="hbrb_server executable")
    parser.add_argument("--proto-dir", required=True, help="the project's proto folder")
    parser.add_argument("--example", required=True, help="examples/python/hbrb_info.py")
    parser.add_argument("--stubs", required=True, help="folder for the generated stubs")
    args = parser.parse_args()

    # The README's recipe, verbatim but for the folders.
    shutil.rmtree(args.stubs, ignore_errors=True)
    os.makedirs(args.stubs)
    well_known = os.path.join(os.path.dirname(grpc_tools.__file__), "_proto")
    protoc = subprocess.run(
        ["/usr/bin/python3", "-m", "grpc_tools.protoc", "-I", args.proto_dir, "-I", well_known,
         f"--python_out={args.stubs}", f"--grpc_python_out={args.stubs}",
         os.path.join(args.proto_dir, "hbrb", "v1", "hbrb.proto")],
        capture_output=True, text=True)
    if protoc.returncode != 0:
        fail(f"grpc_tools.protoc failed: {protoc.stderr}")

    with tempfile.TemporaryDirectory(prefix="hbrb-example-") as tmp:
        vocab = os.path.join(tmp, "voc.txt")
        words = write_vocabulary(vocab)
        server = subprocess.Popen([args.server, "--vocab", vocab, "--listen", "127.0.0.1:0",
                                   "--metrics-listen", "127.0.0.1:0"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        log, port, checksum, metrics_port = [], None, None, None
        for line in server.stdout:
            log.append(line)
            match = re.search(r"metrics on 127\.0\.0\.1:(\d+) ", line)
            if match:
                metrics_port = int(match.group(1))
            match = re.search(r"checksum ([0-9a-f]{8})", line)
            if match:
                checksum = match.group(1)
            match = re.search(r"listening on .*\(port (\d+)\)", line)
            if match:
                port = int(match.group(1))
                break
        # The server logs a line per call: keep reading so its pipe never fills.
        drain = threading.Thread(target=lambda: log.extend(server.stdout), daemon=True)
        drain.start()
        try:
            if port is None or checksum is None or metrics_port is None:
                fail(f"hbrb_server did not start: {''.join(log)}")
            run = subprocess.run(
                ["/usr/bin/python3", args.example, "--stubs", args.stubs,
                 "--server", f"127.0.0.1:{port}"],
                capture_output=True, text=True, timeout=60)
            print(run.stdout, end="")
            if run.returncode != 0:
                fail(f"{args.example} exited with {run.returncode}: {run.stderr}")
            expected = [
                rf"vocabulary  k=3 L=2, {words} words, SCORING_L1, WEIGHTING_TF_IDF",
                rf"checksum    {checksum}",
                r"ORBSLAM_TEXT",
                rf"transform   100 descriptors -> \d+ words \(vocabulary {checksum}\)",
            ]
            for pattern in expected:
                if not re.search(pattern, run.stdout):
                    fail(f"the output lacks /{pattern}/")
            with urllib.request.urlopen(f"http://127.0.0.1:{metrics_port}/metrics",
                                        timeout=10) as response:
                scrape = response.read().decode()
            for series in (f'hbrb_calls_total{{method="Info",code="OK"}} 1',
                           f'hbrb_calls_total{{method="Transform",code="OK"}} 1',
                           f'hbrb_vocabulary_info{{checksum="{checksum}",format="orbslam-txt"}} 1'):
                if series not in scrape.splitlines():
                    fail(f"the scrape lacks the line '{series}':\n{scrape}")
        finally:
            server.terminate()
            server.wait(timeout=30)
            drain.join(timeout=30)
        text = "".join(log)
        for method in ("Info", "Transform"):
            if not re.search(rf"call {method} from \S+: OK in [0-9.]+ ms", text):
                fail(f"no access line for {method} in the server log:\n{text}")
    print("PASS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
