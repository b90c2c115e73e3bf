#!/usr/bin/env python3
"""Writes the seeds of hbrb_fuzz_database, hbrb_fuzz_recovery and
hbrb_fuzz_rpc_convert into tests/fuzz/seeds/ (the formats of docs/formats.md
sections 3 to 5, the wire encoding of proto/hbrb/v1/hbrb.proto). Standard
library only; the output is deterministic, so running it again changes
nothing.

    python3 tests/fuzz/make_seeds.py

(seeds/any/tiny.hbrb, the native vocabulary, is made by hbrb_convert from
seeds/orbslam_text/tiny.txt; the other seeds of seeds/any/ are copies of the
readers' seeds.)
"""
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
SEEDS = os.path.join(HERE, "seeds")


def _crc32c_table():
    table = []
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_TABLE = _crc32c_table()


def crc32c(data, crc=0):
    crc ^= 0xFFFFFFFF
    for byte in data:
        crc = _TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


assert crc32c(b"123456789") == 0xE3069283  # The check value of CRC-32C.

u8 = lambda v: struct.pack("<B", v)
u16 = lambda v: struct.pack("<H", v)
u32 = lambda v: struct.pack("<I", v)
i32 = lambda v: struct.pack("<i", v)
u64 = lambda v: struct.pack("<Q", v)
f32 = lambda v: struct.pack("<f", v)
f64 = lambda v: struct.pack("<d", v)


def sized(data):
    return u32(len(data)) + data


# --- Frame geometry (section 5) ---------------------------------------------

def descriptor(seed):
    return bytes((seed * 37 + i * 11) & 0xFF for i in range(32))


def geometry(n, timestamp=None):
    out = b"HBG1" + u32(n) + u32(1 if timestamp is not None else 0) + u32(0)
    out += f64(timestamp if timestamp is not None else 0.0)
    for i in range(n):
        out += f32(10.0 + i) + f32(20.0 + 2 * i) + f32(45.0 * i) + i32(i % 3)
    for i in range(n):
        out += descriptor(i)
    return out


# --- Place-database snapshot (section 3) -------------------------------------

SNAPSHOT_MAGIC = b"HBRBPDB\0"

# (id, timestamp, metadata, [(word, value)], geometry)
ENTRIES = [
    (0, 1.0, b"first", [(1, 0.25), (4, 0.75)], b""),
    (2, 2.5, b"", [(0, 0.5), (3, 0.5)], geometry(2, 2.5)),
]


def snapshot_body(version, entries, next_id, checksum=0x1234ABCD, scoring=0):
    """Everything after magic and version, before the trailing checksum."""
    out = u32(checksum) + i32(scoring) + u64(next_id) + u64(len(entries))
    for entry_id, timestamp, metadata, words, geom in entries:
        out += u64(entry_id) + f64(timestamp) + sized(metadata) + u32(len(words))
        for word, value in words:
            out += u32(word) + f64(value)
        if version >= 2:
            out += sized(geom)
    return out


def snapshot(version, entries, next_id):
    data = SNAPSHOT_MAGIC + u32(version) + snapshot_body(version, entries, next_id)
    crc = crc32c(data) if version >= 3 else zlib.crc32(data)
    return data + u32(crc)


# --- Write-ahead log (section 4) ---------------------------------------------

def add_payload(entry_id, timestamp, metadata, words, geom=b""):
    out = u8(1) + u64(entry_id) + f64(timestamp) + sized(metadata) + sized(geom)
    out += u32(len(words))
    for word, value in words:
        out += u32(word) + f64(value)
    return out


def erase_payload(entry_id):
    return u8(2) + u64(entry_id)


def frame(payload):
    length = u32(len(payload))
    return length + u32(crc32c(length + payload)) + payload


LOG = [
    add_payload(3, 3.0, b"third", [(2, 1.0)], geometry(1)),
    erase_payload(0),
    add_payload(4, 4.0, b"", [(1, 0.5), (5, 0.5)]),
]
# Records that pass their checksum but do not decode: recovery fails with
# kCorrupt naming "NAME.wal: record I" -- the message is built from the
# decoder's source name, which once dangled (a heap-use-after-free fixed by
# ByteReader keeping its source by value).
UNKNOWN_TYPE = u8(7) + u64(0)
TRUNCATED_ADD = u8(1) + u64(5) + f64(5.0)[:4]
TRAILING_ERASE = erase_payload(0) + b"\0"


def recovery_input(flags, body, payloads):
    """The input layout of fuzz_recovery.cc."""
    return u8(flags) + u16(len(body)) + body + b"".join(u16(len(p)) + p for p in payloads)


# --- hbrb.v1 wire encoding ----------------------------------------------------

def varint(value):
    value &= (1 << 64) - 1
    out = b""
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out += bytes([byte | 0x80])
        else:
            return out + bytes([byte])


def key(field, wire):
    return varint(field << 3 | wire)


def pv(field, value):  # varint
    return key(field, 0) + varint(value)


def pd(field, value):  # double
    return key(field, 1) + f64(value)


def pf32(field, value):  # fixed32
    return key(field, 5) + u32(value)


def pfl(field, value):  # float
    return key(field, 5) + f32(value)


def pb(field, data):  # bytes, string, message
    return key(field, 2) + varint(len(data)) + data


def packed_varints(field, values):
    return pb(field, b"".join(varint(v) for v in values))


def packed_doubles(field, values):
    return pb(field, b"".join(f64(v) for v in values))


def bow_message(words, values):
    return packed_varints(1, words) + packed_doubles(2, values)


DESCRIPTORS = descriptor(1) + descriptor(2)
BOW = bow_message([1, 4, 9], [0.25, 0.5, 0.25])
TRAIN_OPTIONS = (pv(1, 10) + pv(2, 4) + pv(3, 4) + pv(4, 1) + pv(5, 1) + pv(6, 1) + pv(7, 10)
                 + pb(8, b"seed") + pv(9, 2))
KEYPOINT = pfl(1, 10.5) + pfl(2, 20.25) + pfl(3, 90.0) + pv(4, 1)
LOOP_OPTIONS = (pb(1, pv(1, 5)) + pb(2, pv(1, 20)) + pb(3, pd(1, 0.01)) + pb(4, pv(1, 1))
                + pb(6, pd(1, 0.3)) + pb(9, pv(1, 2)) + pb(12, pv(1, 1))
                + pb(13, pb(1, pv(1, 1)) + pb(3, pd(1, 0.8)) + pb(6, pv(1, 8))
                     + pb(10, pv(1, 100))))
JOB_STATUS = (pb(1, b"job-1") + pv(2, 3) + pd(3, 1.0) + pb(4, b"done") + pv(6, 12) + pv(7, 600)
              + pb(8, TRAIN_OPTIONS) + pf32(9, 0xDEADBEEF) + pv(10, 256) + pv(11, 1))

RPC = {
    # Requests (the server's conversions).
    "transform": (0, pb(1, DESCRIPTORS) + pv(2, 1) + pv(3, 4) + pv(4, 7)),
    "transform_batch": (1, pb(1, pb(1, DESCRIPTORS)) + pb(1, pb(1, descriptor(3)) + pv(2, 1))),
    "score": (2, pb(1, pb(1, BOW)) + pb(2, pb(2, descriptor(4))) + pv(3, 1)),
    "add_entry": (3, pb(1, b"db") + pb(3, BOW) + pb(4, b"meta") + pd(5, 1.5)),
    "add_entry_descriptors": (3, pb(1, b"db") + pb(2, DESCRIPTORS)),
    "query": (4, pb(1, b"db") + pb(3, BOW) + pv(4, 5) + pv(5, 100) + pd(6, 0.1) + pv(7, 1)),
    "detect_loop": (5, pb(1, b"db")
                    + pb(2, pb(1, DESCRIPTORS) + pb(2, KEYPOINT) + pb(2, KEYPOINT)
                         + pb(3, pd(1, 12.5)))
                    + pv(3, 1) + pb(4, LOOP_OPTIONS)),
    "upload_training": (6, pb(1, TRAIN_OPTIONS) + pb(2, DESCRIPTORS) + pb(2, descriptor(5))),
    "download": (7, pb(1, b"job-1") + pv(2, 2) + pv(3, 4096)),
    # Responses (the client's conversions).
    "info": (8, pv(1, 10) + pv(2, 4) + pv(3, 3) + pv(4, 5) + pv(5, 1) + pv(6, 1)
             + pf32(7, 0x1234ABCD) + pv(8, 1) + pb(9, b"voc.hbrb") + pb(10, b"0.1.0")
             + pv(11, 4096) + pv(12, 0) + packed_varints(13, [1, 2, 2])),
    "transform_response": (9, pb(1, BOW)
                           + pb(2, pb(1, pv(1, 3) + packed_varints(2, [0, 1]))
                                + pb(1, pv(1, 5) + packed_varints(2, [2])))
                           + pf32(3, 0x1234ABCD) + pv(4, 7) + pv(5, 3)),
    "detect_loop_response": (10, pv(1, 1) + pv(2, 40) + pv(3, 1) + pb(4, pv(1, 3)) + pd(5, 0.2)
                             + pd(6, 0.1) + pv(7, 3) + pd(8, 0.2) + pd(9, 2.0) + pv(10, 2)
                             + pv(11, 4) + pd(12, 3.5) + pv(13, 3) + pv(14, 50) + pv(15, 30)
                             + packed_doubles(16, [0.0, -0.1, 0.2, 0.1, 0.0, -0.3, -0.2, 0.3, 1.0])
                             + pb(17, pd(1, 2.5))),
    "job_status": (11, JOB_STATUS),
    "list_jobs": (12, pb(1, JOB_STATUS) + pb(1, pb(1, b"job-2") + pv(2, 1) + pb(8, TRAIN_OPTIONS))),
    "list_databases": (13, pb(1, pb(1, b"db") + pv(2, 3) + pf32(3, 0x1234ABCD) + pv(4, 5) + pv(5, 1))
                       + pb(2, pb(1, b"broken") + pb(2, b"broken.hbrbdb: checksum mismatch"))),
    "query_response": (14, pb(1, pv(1, 3) + pd(2, 0.5) + pb(3, b"meta") + pd(4, 1.5))),
}


def write(folder, name, data):
    path = os.path.join(SEEDS, folder)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, name), "wb") as out:
        out.write(data)


def main():
    # hbrb_fuzz_database: the input is read as a snapshot, as frame geometry and
    # as the log of an empty database.
    for version in (1, 2, 3):
        write("database", f"snapshot_v{version}.hbrbdb", snapshot(version, ENTRIES, 3))
    write("database", "geometry.hbg", geometry(3, 7.25))
    write("database", "log.wal", b"".join(frame(p) for p in LOG))
    write("database", "log_torn.wal", b"".join(frame(p) for p in LOG)[:-5])
    write("database", "regression_uaf_unknown_record.wal", frame(LOG[0]) + frame(UNKNOWN_TYPE))
    write("database", "regression_uaf_truncated_add.wal", frame(TRUNCATED_ADD))
    write("database", "regression_uaf_trailing_bytes.wal", frame(TRAILING_ERASE))

    # hbrb_fuzz_recovery: flags, snapshot body, log records (fuzz_recovery.cc).
    v1, v2, v3 = (snapshot_body(v, ENTRIES, 3) for v in (1, 2, 3))
    write("recovery", "v3_log.bin", recovery_input(3, v3, LOG))
    write("recovery", "v3_log_compact.bin", recovery_input(3 | 32, v3, LOG))
    write("recovery", "v3_log_mutate.bin", recovery_input(3 | 64, v3, LOG))
    write("recovery", "v3_log_torn.bin", recovery_input(3 | 8, v3, LOG))
    write("recovery", "v3_log_bad_crc.bin", recovery_input(3 | 16, v3, LOG))
    write("recovery", "v3_log_small_records.bin", recovery_input(3 | 128, v3, LOG))
    write("recovery", "v2_log.bin", recovery_input(2, v2, LOG))
    write("recovery", "v1_log.bin", recovery_input(1, v1, LOG[1:]))
    write("recovery", "empty_log.bin", recovery_input(0, b"", [add_payload(0, 0.5, b"x", [(2, 1.0)])]))
    write("recovery", "no_snapshot.bin", recovery_input(4, b"", LOG))
    write("recovery", "regression_uaf_unknown_record.bin",
          recovery_input(3, v3, [LOG[0], UNKNOWN_TYPE]))
    write("recovery", "regression_uaf_truncated_add.bin", recovery_input(0, b"", [TRUNCATED_ADD]))
    write("recovery", "regression_uaf_trailing_bytes.bin", recovery_input(0, b"", [TRAILING_ERASE]))

    # hbrb_fuzz_rpc_convert: the message kind, then its wire encoding.
    for name, (kind, message) in RPC.items():
        write("rpc_convert", name + ".bin", u8(kind) + message)


if __name__ == "__main__":
    main()
