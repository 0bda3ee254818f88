"""Raw values of the I/O map as 16-bit Modbus registers (32-bit values: two, word order set)."""
from __future__ import annotations

from crane_brake_sim.fieldbus.io_map import Signal

WORD_ORDERS = ("big", "little")


def check_word_order(order: str) -> str:
    if order not in WORD_ORDERS:
        raise ValueError(f"modbus.word_order = {order!r}: must be one of "
                         + ", ".join(WORD_ORDERS))
    return order


def pack(sig: Signal, raw: int, order: str = "big") -> list[int]:
    """The register words of a raw value (signed values in two's complement)."""
    if sig.registers == 1:
        return [int(raw) & 0xFFFF]
    u = int(raw) & 0xFFFFFFFF
    hi, lo = u >> 16, u & 0xFFFF
    return [hi, lo] if order == "big" else [lo, hi]


def unpack(sig: Signal, words: list[int], order: str = "big") -> int:
    """The raw value of register words (signed as the signal's type says)."""
    if sig.registers == 1:
        u = int(words[0]) & 0xFFFF
        return u - 0x10000 if sig.type == "int16" and u >= 0x8000 else u
    hi, lo = (words[0], words[1]) if order == "big" else (words[1], words[0])
    u = ((int(hi) & 0xFFFF) << 16) | (int(lo) & 0xFFFF)
    return u - 0x100000000 if sig.type == "int32" and u >= 0x80000000 else u
