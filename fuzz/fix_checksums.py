#!/usr/bin/env python3
"""Recomputes the checksums of .nrf model files (docs/format.md): the CRC-32 of every tensor's
bytes (its descriptor, bytes 56..59) and then the header CRC-32 (preamble bytes 60..63, over the
preamble before it and the header after it).

Fuzzing builds accept any checksum, so the inputs libFuzzer finds usually carry stale ones; an
ordinary build stops at the checksum and never reaches the code the input was saved to guard.
Run this on every .nrf added to fuzz/regress/nrf/:

    python3 fuzz/fix_checksums.py fuzz/regress/nrf/*.nrf      # rewrite in place
    python3 fuzz/fix_checksums.py --check fuzz/regress/nrf    # exit 1 if any is stale

Only the checksum fields change; a descriptor that points outside the file is left as it is (the
reader refuses it before any checksum is compared)."""
import os
import struct
import sys
import zlib

MAGIC = b"NRFC\r\n\x1a\n"
PRE_SIZE, PRE_CRC_OFF, KV_FIXED, TD_FIXED = 64, 60, 8, 64


def pad8(n):
    return (n + 7) & ~7


def fixed(b):
    """Returns b with its checksums recomputed, or None when it is not an .nrf container."""
    if len(b) < PRE_SIZE or b[:8] != MAGIC:
        return None
    b = bytearray(b)
    hs, data_off = struct.unpack_from("<QQ", b, 24)
    nkv, nt = struct.unpack_from("<II", b, 40)
    if data_off < PRE_SIZE or data_off > len(b) or hs > data_off - PRE_SIZE:
        return bytes(b)
    hend = PRE_SIZE + hs
    pos = PRE_SIZE
    for _ in range(nkv):
        if hend - pos < KV_FIXED:
            break
        kl, _type, vl = struct.unpack_from("<HHI", b, pos)
        pos += KV_FIXED + pad8(kl) + pad8(vl)
    for _ in range(nt):
        if pos > hend or hend - pos < TD_FIXED:
            break
        (nl,) = struct.unpack_from("<H", b, pos)
        off, nbytes = struct.unpack_from("<QQ", b, pos + 40)
        if off <= len(b) and nbytes <= len(b) - off:
            struct.pack_into("<I", b, pos + 56, zlib.crc32(bytes(b[off:off + nbytes])))
        pos += TD_FIXED + pad8(nl)
    crc = zlib.crc32(bytes(b[:PRE_CRC_OFF]))
    crc = zlib.crc32(bytes(b[PRE_SIZE:data_off]), crc)
    struct.pack_into("<I", b, PRE_CRC_OFF, crc)
    return bytes(b)


def files(args):
    for a in args:
        if os.path.isdir(a):
            for n in sorted(os.listdir(a)):
                if n.endswith(".nrf"):
                    yield os.path.join(a, n)
        else:
            yield a


def main(argv):
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    if not args:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    stale = 0
    for p in files(args):
        with open(p, "rb") as f:
            b = f.read()
        nb = fixed(b)
        if nb is None:
            print("%s: not a .nrf file, left as it is" % p)
            continue
        if nb == b:
            continue
        stale += 1
        if check:
            print("%s: stale checksums (run fuzz/fix_checksums.py on it)" % p)
        else:
            tmp = p + ".tmp"
            with open(tmp, "wb") as f:
                f.write(nb)
            os.replace(tmp, p)
            print("%s: checksums fixed" % p)
    return 1 if check and stale else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
