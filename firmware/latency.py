"""Worst-case latency of the PPS latch, from the compiled firmware's own instructions.

    python3 firmware/latency.py [firmware/build-uno/firmware.elf]

The PPS handler (INT0, the highest-priority interrupt) reads TCNT1 a fixed number of cycles
after it is entered. Before it can be entered, whatever holds interrupts off must end: one
other handler (after a handler returns, a pending INT0 goes first), or one of loop()'s
critical sections (between cli and sei). The worst case is therefore

    longest handler or critical section + the AVR's response (4 cycles, plus up to 4 to
    finish a multi-cycle instruction, plus 4 to wake from idle) + the vector's jmp (3)
    + the PPS handler's own cycles up to its read of TCNT1L,

which must stay below one tick of the 32768 Hz counter (488 cycles at 16 MHz) for the
latched count to be the edge's own or the next. Each handler's longest path is found on
its control-flow graph from ``avr-objdump -d`` (calls inlined, every branch both ways);
a critical section is counted straight through. Prints the figures and exits 1 when the
bound is a tick or more.
"""

from __future__ import annotations

import functools
import re
import subprocess
import sys
from pathlib import Path

CPU_HZ = 16_000_000
TICK_CYCLES = CPU_HZ / 32768
RESPONSE = 4 + 4 + 4  # interrupt response, a multi-cycle instruction to finish, idle wake-up
VECTOR_JMP = 3
CYCLES = {"push": 2, "pop": 2, "lds": 2, "sts": 2, "ld": 2, "st": 2, "ldd": 2, "std": 2,
          "reti": 4, "ret": 4, "call": 4, "rcall": 3, "rjmp": 2, "jmp": 3, "mul": 2,
          "adiw": 2, "sbiw": 2, "lpm": 3}
BRANCHES = ("brne", "breq", "brcs", "brcc", "brlt", "brge", "brsh", "brlo", "brpl", "brmi",
            "brvs", "brvc", "brtc", "brts", "brhs", "brhc", "brid", "brie")
SKIPS = ("sbrc", "sbrs", "sbic", "sbis", "cpse")
PPS_VECTOR = "__vector_1"  # INT0
TCNT1L = "0x0084"


def functions(disassembly: str) -> dict[str, list[tuple[int, str, str]]]:
    out: dict[str, list[tuple[int, str, str]]] = {}
    cur = None
    for line in disassembly.splitlines():
        m = re.match(r"^([0-9a-f]+) <(.+)>:$", line)
        if m:
            cur = m.group(2)
            out[cur] = []
            continue
        m = re.match(r"^\s+([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*\t(\S+)\s*(.*)$", line)
        if m and cur:
            out[cur].append((int(m.group(1), 16), m.group(2), m.group(3)))
    return out


def longest_path(funcs: dict, name: str) -> int:
    """Cycles of the longest path through function ``name`` (to its ret/reti)."""
    ins = funcs[name]
    index = {a: k for k, (a, _, _) in enumerate(ins)}

    def target(args: str) -> int | None:
        t = re.search(r"0x([0-9a-f]+) <", args)
        return index.get(int(t.group(1), 16)) if t else None

    on_path: set[int] = set()

    @functools.lru_cache(None)
    def lp(k: int) -> int:
        # a jump back (the compiler shares a tail) is followed; one to an instruction
        # already on the path would be a loop, which no handler may have
        if k >= len(ins):
            return 0
        if k in on_path:
            raise SystemExit(f"{name} loops at {ins[k][0]:#x}: no bound on its length")
        on_path.add(k)
        try:
            return step(k)
        finally:
            on_path.discard(k)

    def step(k: int) -> int:
        _, op, args = ins[k]
        if op in ("ret", "reti"):
            return CYCLES[op]
        c = CYCLES.get(op, 1)
        if op in ("call", "rcall"):
            m = re.search(r"<([^>+]+)>", args)
            if m and m.group(1) in funcs and m.group(1) != name:
                c += longest_path(funcs, m.group(1))
        if op in BRANCHES:
            t = target(args)
            return max(1 + lp(k + 1), 2 + (lp(t) if t is not None else 0))
        if op in ("rjmp", "jmp"):
            t = target(args)
            return c + (lp(t) if t is not None else 0)
        if op in SKIPS:
            return max(1 + lp(k + 1), 2 + lp(k + 2))
        return c + lp(k + 1)

    return lp(0)


def critical_sections(funcs: dict) -> int:
    """The longest stretch between a cli and the next sei (or SREG restore), outside the
    handlers, counted straight through."""
    worst = 0
    for name, ins in funcs.items():
        if name.startswith("__vector"):
            continue
        inside, t = False, 0
        for _, op, args in ins:
            if op == "cli":
                inside, t = True, 0
                continue
            if inside:
                t += CYCLES.get(op, 1) + (1 if op in BRANCHES else 0)
                if op == "sei" or (op == "out" and "0x3f" in args):
                    worst = max(worst, t)
                    inside = False
    return worst


def to_latch(funcs: dict) -> int:
    """Cycles from entering the PPS handler to its read of TCNT1L."""
    t = 0
    for _, op, args in funcs[PPS_VECTOR]:
        t += CYCLES.get(op, 1)
        if TCNT1L in args:
            return t
    raise SystemExit(f"{PPS_VECTOR} never reads TCNT1: is INT0 still the PPS?")


def report(elf: Path) -> tuple[int, dict[str, int]]:
    dis = subprocess.run(["avr-objdump", "-d", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    funcs = functions(dis)
    handlers = {n: longest_path(funcs, n) for n in funcs
                if n.startswith("__vector_") and n != PPS_VECTOR}
    handlers["critical sections (loop)"] = critical_sections(funcs)
    worst = max(handlers.values()) + RESPONSE + VECTOR_JMP + to_latch(funcs)
    return worst, handlers


def main() -> int:
    elf = Path(sys.argv[1] if len(sys.argv) > 1 else
               Path(__file__).parent / "build-uno/firmware.elf")
    worst, handlers = report(elf)
    for n, c in sorted(handlers.items(), key=lambda kv: -kv[1]):
        print(f"{n:28s} {c:4d} cycles  {c / CPU_HZ * 1e6:5.1f} us")
    print(f"worst-case PPS latency {worst} cycles = {worst / CPU_HZ * 1e6:.1f} us; one tick is "
          f"{TICK_CYCLES:.0f} cycles = {1e6 / 32768:.1f} us")
    return 0 if worst < TICK_CYCLES else 1


if __name__ == "__main__":
    sys.exit(main())
