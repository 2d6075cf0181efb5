"""URScript export: one program per UR10 unit that a Universal Robots controller runs.

``controller/robot{k}.script`` plays the robot's executed trajectory (4 ms, the one in
``executed/robot{k}.npz``) with ``servoj``, and runs the interlocks of ``interlocks.json`` as
digital-I/O handshakes with the cell PLC:

- ``SIGNAL IL<n>``: on the tick where this robot passes the step its partner waits for, it
  sets its output bit ``n`` (``write_output_boolean_register(n, True)``; the bit stays set
  until the next program start clears it: a robot never goes back, so a passed step stays
  passed). The PLC copies it to the waiter's input bit ``n``.
- ``WAIT IL<n>``: at the interlock's hold step the robot reads its input bit ``n``
  (``read_input_boolean_register(n)``), written by the PLC from the signaller's output bit.
  Where the trajectory holds the step at rest, it waits there
  (``while not ...: sync() end``). Where it passes the hold step in motion (its partner is
  nominally early enough), the bits are read at the latest braking point instead: the
  bits of every interlock with that hold step (one per partner it waits for there),
  ``if read_input_boolean_register(a) and read_input_boolean_register(b):``. All set, the
  program goes on as executed; any not set (a partner is late), it runs the brake variant
  of ``sim.execution.timing`` (a jerk-limited brake to rest at the hold step, waiting there
  until every one of those bits is set, restart) up to the next standstill, where both
  branches meet again. Where that brake
  would have to begin before an earlier hold step the robot passes at rest, the robot
  instead also waits for the later bit on the earlier hold (``rest_waits``). So a late
  partner never makes a robot stop in one tick.

Boolean registers 0-63 are the fieldbus (PROFINET / EtherNet/IP / Modbus) bit image between
the UR controller and the PLC; interlock ``n`` uses bit ``n`` (a program needs at most 64).

The rail axis: a UR controller drives only the six arm joints. The carriage is an external
axis of the cell PLC; the program writes its position setpoint in metres (along the rail,
``executed`` joint 0) to output float register 0 before every ``servoj``, and the PLC's
axis follows it as a cyclic position setpoint at the same 4 ms (e-Series: every second
2 ms control cycle). ``t=0.004`` makes every ``servoj`` last one tick.

Numbers are written positionally with the shortest digits that read back exactly
(``numpy.format_float_positional(unique=True)``), so :func:`read_urscript` gives the same
float64 trajectory bit for bit.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from robots.errors import InputFileError

from .limits import DT_S

SERVOJ = "servoj(q, t=0.004, lookahead_time=0.03, gain=300)"
TICK_LINE = re.compile(r"^\s*fs_tick\(\[([^\]]*)\], ([^)]*)\)$")
_SIGNAL = re.compile(r"^\s*write_output_boolean_register\((\d+), True\)$")
_WAIT = re.compile(r"^\s*while not read_input_boolean_register\((\d+)\):$")
_IF = re.compile(r"^\s*if (read_input_boolean_register\(\d+\)(?: and read_input_boolean_register"
                 r"\(\d+\))*):$")
BIT_READ = re.compile(r"read_input_boolean_register\((\d+)\)")


class URBranch(NamedTuple):
    """A brake branch read back: the interlocks whose bits it reads (all of them: those
    that share its hold step), the nominal tick where it starts, and the braked joint
    trajectory ``q (B, 7)`` up to where it meets the nominal one again."""

    interlocks: tuple
    tick: int
    q: np.ndarray
    meet_tick: int


class URProgram(NamedTuple):
    """A URScript program read back: nominal ``t (T,)``, ``q (T, 7)`` (rail first), the
    events per tick, and the brake branches."""

    t: np.ndarray
    q: np.ndarray
    events: tuple
    branches: tuple


def format_number(x: float) -> str:
    return np.format_float_positional(float(x), unique=True, trim="-")


def positional(text: str) -> str:
    """:func:`format_number` of the float whose ``repr`` is ``text`` (the same shortest digits;
    only exponent forms need numpy's positional formatting)."""
    if "e" in text or "n" in text:  # 1e-05, inf, nan
        return format_number(float(text))
    return text[:-2] if text.endswith(".0") else text


def _tick_lines(q: np.ndarray, q_text: list[str] | None = None) -> list[str]:
    """One ``fs_tick(...)`` line per row of ``q (T, 7)`` (rail first); ``q_text``: the
    ``repr`` of every value (``sim.execution.export.float_texts``) when known."""
    from .export import float_texts

    q = np.asarray(q, dtype=np.float64).reshape(-1, 7)
    texts = [x[:-2] if x.endswith(".0") else x
             for x in (float_texts(q) if q_text is None else q_text)]
    joined = " ".join(texts)
    if "e" in joined or "n" in joined:  # the rare exponent forms (1e-05), inf, nan
        texts = [positional(x) if ("e" in x or "n" in x) else x for x in texts]
    return [f"fs_tick([{', '.join(texts[7 * k + 1:7 * k + 7])}], {texts[7 * k]})"
            for k in range(len(q))]


def _all_bits(bits) -> str:
    """URScript condition: every input bit of ``bits`` is set."""
    return " and ".join(f"read_input_boolean_register({n})" for n in bits)


def _crossings(step: np.ndarray, value: float) -> int | None:
    """The first tick where the non-decreasing ``step`` reaches ``value``."""
    k = int(np.searchsorted(step, value - 1e-9, side="left"))
    return k if k < len(step) else None


def _events(robot: int, step: np.ndarray, interlocks, skip_waits=()) -> dict[int, list[str]]:
    """URScript lines to put before each tick: signals where ``step`` passes a partner's
    step, waits where it stands on a hold step (``skip_waits``: interlocks taken care of
    by a brake branch)."""
    out: dict[int, list[str]] = {}
    for n, il in enumerate(interlocks):
        if il.signaller == robot:
            k = _crossings(step, il.passed_step + 1)
            if k is not None:
                out.setdefault(k, []).append(f"write_output_boolean_register({n}, True)")
        if il.waiter == robot and n not in skip_waits:
            k = _crossings(step, il.enter_step - 1)
            if k is not None:
                out.setdefault(k, []).extend([
                    f"while not read_input_boolean_register({n}):", "  sync()", "end"])
    return out


def _body(lines: list[str], ticks: list[str], events: dict[int, list[str]], first: int,
          last: int, indent: str) -> None:
    for k in range(first, last):
        for e in events.get(k, ()):
            lines.append(indent + e)
        lines.append(indent + ticks[k])


def brake_branches(robot: int, step: np.ndarray, program_q: np.ndarray, standstill: np.ndarray,
                   variants, interlocks, spline=None) -> list[tuple]:
    """Where the executed trajectory passes one of its hold steps in motion: ``(interlocks
    (every interlock of this robot with that hold step, sorted), start tick, meet tick,
    braked q (B, 7), its program steps (B,), its hold tick within B)``. The branch starts on
    the tick of the variant's latest braking point and ends on the first standstill step
    after the restart, where the nominal trajectory (at ``meet tick``) stands too.
    ``spline``: ``timing.program_spline(program_q)`` when the caller has it (one per
    program, not one per branch)."""
    from .timing import joint_positions, program_spline

    if spline is None:
        spline = program_spline(program_q)

    out = []
    for r, v in variants:
        if r != robot:
            continue
        ils = [n for n, il in enumerate(interlocks)
               if il.waiter == robot and il.enter_step - 1 == v.hold]
        start = _crossings(step, float(np.interp(v.tau_start, np.arange(len(v.plan.sigma)),
                                                 v.plan.sigma)))
        if not ils or start is None:
            continue
        sig = v.plan.sigma
        # the variant is the plan itself up to its braking point, where the execution
        # follows the plan tick by tick (nothing holds in motion): the tick before the start
        # locates the variant's sample of the start tick
        prev = int(np.searchsorted(sig, step[start - 1] - 1e-9)) if start > 0 else -1
        if start == 0 or prev >= len(sig) or abs(sig[prev] - step[start - 1]) > 1e-9:
            continue
        # the first standstill step the restarted plan stands on (from its join tick on)
        tail = sig[v.join_tick:len(sig) - 1]
        near = np.round(tail)
        ok = (np.abs(tail - near) < 1e-9) & standstill[
            np.clip(near.astype(np.int64), 0, len(standstill) - 1)]
        j = v.join_tick + (int(np.argmax(ok)) if ok.any() else len(tail))
        meet = _crossings(step, sig[j])
        if meet is None or meet <= start or abs(step[meet] - sig[j]) > 1e-9:
            continue
        branch = sig[prev + 1:j + 1]
        out.append((tuple(ils), start, meet, joint_positions(program_q, branch, spline), branch,
                    v.rest_tick - (prev + 1)))
    kept, end = [], 0
    for b in sorted(out, key=lambda b: b[1]):
        if b[1] >= end:  # overlapping branches: the later one keeps a plain wait
            kept.append(b)
            end = b[2]
    return kept


def write_urscript(path: str | Path, robot: int, step: np.ndarray, q: np.ndarray,
                   interlocks, branches=(), extra_waits=(),
                   q_text: list[str] | None = None) -> Path:
    """Write one UR10's URScript program (atomic); see the module text for the format.

    ``step (T,)`` and ``q (T, 7)``: the executed trajectory; ``branches``: from
    :func:`brake_branches`; ``extra_waits``: synthetic interlocks
    (``sim.execution.timing.rest_waits``): at a hold step it stands on, the robot also waits
    for the bit of a later hold it could not brake for once it goes on. ``q_text``: the
    ``repr`` of every value of ``q`` when the caller has it (``export.float_texts``).
    """
    from robots.files import atomic_write_text

    q = np.asarray(q, dtype=np.float64)
    step = np.asarray(step, dtype=np.float64)
    ticks = _tick_lines(q, q_text)
    skip = {n for b in branches for n in b[0]}
    events = _events(robot, step, interlocks, skip)
    for x in extra_waits:
        if x.waiter != robot:
            continue
        k = _crossings(step, x.enter_step - 1)
        for n, il in enumerate(interlocks):
            if k is not None and (il.waiter, il.signaller, il.passed_step) == (
                    robot, x.signaller, x.passed_step):
                events.setdefault(k, []).extend([
                    f"while not read_input_boolean_register({n}):", "  sync()", "end"])
    lines = [f"# fibresim executed trajectory of robot{robot}: {len(q)} ticks of 4 ms,",
             "# interlocks as boolean-register handshakes with the PLC, rail setpoint in",
             "# output float register 0 (metres); see sim/execution/urscript.py",
             f"def fibresim_robot{robot}():",
             "  def fs_tick(q, rail):",
             "    write_output_float_register(0, rail)",
             f"    {SERVOJ}",
             "  end"]
    mine = sorted({n for n, il in enumerate(interlocks) if il.signaller == robot})
    lines += [f"  write_output_boolean_register({n}, False)" for n in mine]
    k = 0
    for bits, start, meet, bq, bsig, hold in branches:
        _body(lines, ticks, events, k, start, "  ")
        lines.append(f"  if {_all_bits(bits)}:")
        _body(lines, ticks, events, start, meet, "    ")
        lines.append("  else:")
        # the signals this robot gives on the way, later when it brakes
        signals: dict[int, list[str]] = {}
        for m, il in enumerate(interlocks):
            t_nominal = _crossings(step, il.passed_step + 1)
            if il.signaller == robot and t_nominal is not None and start <= t_nominal < meet:
                i = _crossings(bsig, il.passed_step + 1)
                signals.setdefault(len(bq) - 1 if i is None else i, []).append(
                    f"write_output_boolean_register({m}, True)")
        branch_ticks = _tick_lines(bq[:len(bq) - 1])
        for i in range(len(bq) - 1):
            lines += ["    " + e for e in signals.get(i, ())]
            if i == hold:
                lines += [f"    while not ({_all_bits(bits)}):", "      sync()", "    end"]
            lines.append("    " + branch_ticks[i])
        lines.append("  end")
        k = meet
    _body(lines, ticks, events, k, len(q), "  ")
    lines += ["end", f"fibresim_robot{robot}()", ""]
    return atomic_write_text(Path(path), "\n".join(lines))


def _floats(text: str, path: Path, n: int) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise InputFileError(f"{path}: line {n} holds a number that does not parse") from None


def read_urscript(path: str | Path, max_bytes: int = 1 << 30) -> URProgram:
    """Read a program written by :func:`write_urscript` back (``InputFileError`` naming the
    file and line): the nominal trajectory (every ``if`` taken), events, brake branches."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: URScript program not found")
    if path.stat().st_size > max_bytes:
        raise InputFileError(f"{path}: larger than {max_bytes} bytes")
    nominal: list[list[float]] = []
    events: list[list[str]] = [[]]
    branches = []
    mode = "top"  # top | then | else
    branch_q: list[list[float]] = []
    branch_il: tuple = ()
    branch_tick = -1
    pending: list[str] = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        m = TICK_LINE.match(line)
        if m:
            arm = _floats(m.group(1), path, n)
            if len(arm) != 6:
                raise InputFileError(f"{path}: line {n}: fs_tick needs 6 arm joints")
            row = [_floats(m.group(2), path, n)[0], *arm]
            if mode == "else":
                branch_q.append(row)
            else:
                nominal.append(row)
                events[-1].extend(pending)
                pending = []
                events.append([])
            continue
        if mode == "else" and s == "end" and not line.startswith("    "):
            branches.append(URBranch(branch_il, branch_tick, np.array(branch_q).reshape(-1, 7),
                                     len(nominal)))
            mode, branch_q = "top", []
            continue
        m = _IF.match(line)
        if m:
            bits = tuple(int(x) for x in BIT_READ.findall(m.group(1)))
            mode, branch_il, branch_tick = "then", bits, len(nominal)
            continue
        if s == "else:" and mode == "then":
            mode = "else"
            continue
        if mode == "else":
            continue
        m = _SIGNAL.match(line)
        if m:
            pending.append(f"SIGNAL IL{m.group(1)}")
            continue
        m = _WAIT.match(line)
        if m:
            pending.append(f"WAIT IL{m.group(1)}")
    if not nominal:
        raise InputFileError(f"{path}: no fs_tick lines: not a fibresim URScript program")
    q = np.array(nominal, dtype=np.float64)
    return URProgram(np.arange(len(q), dtype=np.float64) * DT_S, q,
                     tuple(tuple(e) for e in events[:-1]), tuple(branches))
