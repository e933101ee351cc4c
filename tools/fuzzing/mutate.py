"""Seeded mutations of bytes and text: bit flips, CRC-bounded bursts, cuts, splices, odd tokens.

Every mutator takes a ``random.Random`` and returns ``(new, description)``. ``burst16`` changes bits
inside one 16-bit window only (counted in the CRC's own bit order): a 16-bit CRC (CRC-16/ARC,
CRC-16/BUYPASS) detects every such error, so a frame mutated that way and still accepted is a real
defect.
"""

from __future__ import annotations

import random

INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF, 0x0D, 0x0A, 0x07, 0x20, 0x2C, 0x22, 0xFD, 0x55)

# Text that parsers of numbers, CSV cells and TOML values tend to get wrong.
ODD_TOKENS = (
    "", " ", "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e309", "-1e309", "1e-400", "-0", "0", "-1",
    "1_0", "0x10", "0b1", "1,5", "1.5.5", "+", "-", ".", "e5", "1e", "٣", "１２", "null", "None", "true", "false",
    "[]", "{}", "\"", "'", "\\", "\x00", "\ufeff1", "9" * 25, "9" * 5000, "-" + "9" * 25, "1" * 400 + ".0",
    "é", "\U0001f600", "a" * 300, "\t1", "1\r", "12 34",
)
# TOML values of every kind, for replacing a value in a profile line.
ODD_TOML_VALUES = (
    "nan", "inf", "-inf", "+nan", "0", "-1", "1e309", "9223372036854775807", "9223372036854775808",
    "-9223372036854775809", "1" * 5000, "0x7FFFFFFF", "true", "false", '""', '"x"', '"${sim.nope}"', "[]",
    "[1, 2]", "[1.0, 2.0, 3.0]", "[nan, 0.0, 0.0]", "[inf, 0.0, 0.0]", "[[1]]", "{}", "{ a = 1 }",
    "1979-05-27T07:32:00Z", "1e-400", "0.0", "1.5", '"/dev/null"', '"../../etc"', "'''x'''", '"\\u0000"',
)


def bit_flips(data: bytes, rng: random.Random, k: int | None = None) -> tuple[bytes, str]:
    if not data:
        return data, "flip (empty)"
    out = bytearray(data)
    k = k if k is not None else rng.choice((1, 1, 1, 2, 3))
    bits = []
    for _ in range(k):
        bit = rng.randrange(8 * len(out))
        out[bit // 8] ^= 0x80 >> (bit % 8)
        bits.append(bit)
    return bytes(out), f"flip bits {bits}"


def burst16(data: bytes, rng: random.Random, lsb_first: bool = False) -> tuple[bytes, str]:
    """Flip a non-empty set of bits all within one 16-bit window (an error any CRC-16 must catch).

    The window is contiguous in the order the CRC reads the bits: most significant bit first for a
    plain CRC (CRC-16/BUYPASS), least significant first for a reflected one (CRC-16/ARC, which also
    matches a UART's bit order on the wire). A window in the wrong order is up to 30 bits long.
    """
    if not data:
        return data, "burst (empty)"
    n_bits = 8 * len(data)
    width = min(16, n_bits)
    start = rng.randrange(n_bits - width + 1)
    mask = 0
    while mask == 0:
        mask = rng.getrandbits(width)
    out = bytearray(data)
    for i in range(width):
        if mask >> i & 1:
            bit = start + i
            out[bit // 8] ^= (1 << (bit % 8)) if lsb_first else (0x80 >> (bit % 8))
    return bytes(out), f"burst16{' lsb-first' if lsb_first else ''} at bit {start} mask {mask:#x}"


def replace_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    if not data:
        return bytes([rng.randrange(256)]), "replace (empty -> 1 byte)"
    out = bytearray(data)
    k = rng.choice((1, 1, 2, 4))
    pos = []
    for _ in range(k):
        i = rng.randrange(len(out))
        out[i] = rng.choice(INTERESTING_BYTES) if rng.random() < 0.5 else rng.randrange(256)
        pos.append(i)
    return bytes(out), f"replace bytes at {pos}"


def insert_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    i = rng.randrange(len(data) + 1)
    k = rng.choice((1, 1, 2, 3, 8))
    chunk = bytes(rng.choice(INTERESTING_BYTES) if rng.random() < 0.5 else rng.randrange(256) for _ in range(k))
    return data[:i] + chunk + data[i:], f"insert {chunk.hex()} at {i}"


def delete_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    if not data:
        return data, "delete (empty)"
    i = rng.randrange(len(data))
    k = rng.choice((1, 1, 2, 4, len(data)))
    return data[:i] + data[i + k :], f"delete {k} at {i}"


def truncate(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    if not data:
        return data, "truncate (empty)"
    k = rng.randrange(len(data))
    return data[:k], f"truncate to {k}"


def extend(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    k = rng.choice((1, 2, 5, 20))
    return data + rng.randbytes(k), f"extend by {k}"


def duplicate(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    if not data:
        return data, "duplicate (empty)"
    i = rng.randrange(len(data))
    j = rng.randrange(i, len(data)) + 1
    return data[:j] + data[i:j] + data[j:], f"duplicate [{i}:{j}]"


def swap_chunks(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    if len(data) < 2:
        return data, "swap (short)"
    i, j = sorted(rng.sample(range(len(data)), 2))
    out = bytearray(data)
    out[i], out[j] = out[j], out[i]
    return bytes(out), f"swap {i},{j}"


BYTE_MUTATORS = (bit_flips, burst16, replace_bytes, insert_bytes, delete_bytes, truncate, extend, duplicate,
                 swap_chunks)


def mutate_bytes(data: bytes, rng: random.Random, rounds: int | None = None) -> tuple[bytes, str]:
    """One to three random byte mutations in a row."""
    rounds = rounds if rounds is not None else rng.choice((1, 1, 1, 2, 3))
    notes = []
    for _ in range(rounds):
        data, note = rng.choice(BYTE_MUTATORS)(data, rng)
        notes.append(note)
    return data, "; ".join(notes)


# ---------------------------------------------------------------------------------------------
# text


def mutate_lines(text: str, rng: random.Random) -> tuple[str, str]:
    """A line-level edit: delete, duplicate, swap, or blank a line."""
    lines = text.split("\n")
    if len(lines) < 2:
        return text, "lines (short)"
    i = rng.randrange(len(lines))
    op = rng.choice(("delete", "duplicate", "swap", "blank", "move"))
    if op == "delete":
        del lines[i]
    elif op == "duplicate":
        lines.insert(i, lines[i])
    elif op == "swap":
        j = rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    elif op == "blank":
        lines[i] = ""
    else:
        line = lines.pop(i)
        lines.insert(rng.randrange(len(lines) + 1), line)
    return "\n".join(lines), f"{op} line {i}"


def replace_csv_cell(text: str, rng: random.Random) -> tuple[str, str]:
    """Replace one comma-separated cell of one line by an odd token."""
    lines = text.split("\n")
    i = rng.randrange(len(lines))
    cells = lines[i].split(",")
    j = rng.randrange(len(cells))
    token = rng.choice(ODD_TOKENS)
    cells[j] = token
    lines[i] = ",".join(cells)
    return "\n".join(lines), f"cell {i},{j} -> {token[:20]!r}"


def mutate_text(text: str, rng: random.Random) -> tuple[str, str]:
    """A text edit; byte-level edits are decoded back leniently (they may leave invalid UTF-8 out)."""
    choice = rng.random()
    if choice < 0.35:
        return replace_csv_cell(text, rng)
    if choice < 0.6:
        return mutate_lines(text, rng)
    data, note = mutate_bytes(text.encode(), rng)
    return data.decode("utf-8", errors="surrogateescape"), note
