#!/usr/bin/python3
"""Asks an hbrb_server what it serves and turns descriptors into a bag-of-words
vector, with stubs generated from the project's .proto files by grpc_tools.

Generate the stubs once (Debian 12: python3-grpcio python3-grpc-tools
python3-protobuf, run by /usr/bin/python3):

    /usr/bin/python3 -m grpc_tools.protoc -I proto \\
        -I /usr/lib/python3/dist-packages/grpc_tools/_proto \\
        --python_out=stubs --grpc_python_out=stubs \\
        proto/hbrb/v1/hbrb.proto

then:

    /usr/bin/python3 examples/python/hbrb_info.py --stubs stubs --server 127.0.0.1:50051

Descriptors are read from --descriptors FILE (N x 32 packed bytes, as
`hbrb_client` and the API take them); without it, 100 random descriptors are
sent. Exit codes: 0 done, 1 a call failed, 2 usage.
"""
import argparse
import os
import random
import sys


def import_stubs(stubs_dir):
    sys.path.insert(0, stubs_dir)
    # protoc writes modules, not packages: make the folders importable.
    for package in ("hbrb", os.path.join("hbrb", "v1")):
        path = os.path.join(stubs_dir, package, "__init__.py")
        if not os.path.exists(path):
            open(path, "a").close()
    from hbrb.v1 import hbrb_pb2, hbrb_pb2_grpc  # noqa: E402
    return hbrb_pb2, hbrb_pb2_grpc


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--server", default="127.0.0.1:50051", help="HOST:PORT of hbrb_server")
    parser.add_argument("--stubs", required=True, help="folder of the generated *_pb2*.py files")
    parser.add_argument("--descriptors", help="file of N x 32 packed ORB descriptors")
    parser.add_argument("--token", default=os.environ.get("HBRB_TOKEN"),
                        help="bearer token (default: $HBRB_TOKEN)")
    parser.add_argument("--tls-ca", help="PEM CA of a TLS server")
    parser.add_argument("--timeout", type=float, default=10, help="seconds per call")
    args = parser.parse_args()

    import grpc
    hbrb_pb2, hbrb_pb2_grpc = import_stubs(args.stubs)

    if args.tls_ca:
        with open(args.tls_ca, "rb") as ca:
            channel = grpc.secure_channel(args.server, grpc.ssl_channel_credentials(ca.read()))
    else:
        channel = grpc.insecure_channel(args.server)
    metadata = [("authorization", f"Bearer {args.token}")] if args.token else []

    if args.descriptors:
        with open(args.descriptors, "rb") as f:
            descriptors = f.read()
        if len(descriptors) % 32 != 0:
            print(f"{args.descriptors}: {len(descriptors)} bytes is not a whole number of "
                  "32-byte descriptors", file=sys.stderr)
            return 2
    else:
        rng = random.Random(1)
        descriptors = bytes(rng.getrandbits(8) for _ in range(32 * 100))

    vocabulary = hbrb_pb2_grpc.VocabularyServiceStub(channel)
    try:
        info = vocabulary.Info(hbrb_pb2.InfoRequest(), timeout=args.timeout, metadata=metadata)
        print(f"server      hbrb_server {info.server_version} at {args.server}")
        print(f"vocabulary  k={info.k} L={info.L}, {info.num_words} words, "
              f"{hbrb_pb2.Scoring.Name(info.scoring)}, "
              f"{hbrb_pb2.Weighting.Name(info.weighting)}")
        print(f"checksum    {info.checksum:08x}")
        print(f"source      {info.source} "
              f"({hbrb_pb2.VocabularyFormat.Name(info.source_format)})")

        response = vocabulary.Transform(hbrb_pb2.TransformRequest(descriptors=descriptors),
                                        timeout=args.timeout, metadata=metadata)
    except grpc.RpcError as error:
        print(f"{args.server}: {error.code().name}: {error.details()}", file=sys.stderr)
        return 1
    bow = response.bow
    print(f"transform   {response.num_descriptors} descriptors -> {len(bow.words)} words "
          f"(vocabulary {response.vocabulary_checksum:08x})")
    top = sorted(zip(bow.values, bow.words), reverse=True)[:5]
    print("top words   " + ", ".join(f"{word}:{value:.4f}" for value, word in top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
