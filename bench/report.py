"""Write a benchmark script's figures into ``docs/benchmarks.md``.

Each script in ``bench/`` prints its figures and, at its end, records them
with one call, so the page always holds the latest figures as a table and
names the machine they were measured on once, at its top::

    from report import record          # bench/ is on sys.path for a bench script

    record("render", [
        ("render 960x540, 2 lights", "0.210 s", "0.25 s"),
        ("peak memory, 1920x1080 with 1M triangles", "0.51 GiB", "1.5 GiB"),
        ("render vs triangles, 48k", "0.112 s", None),      # no target
    ], note="Medians of 5.", script="bench_render.py")

API
---
``record(section, rows, note=None, *, script=None, title=None, path=BENCHMARKS)``
    Rewrites the part of ``path`` between ``<!-- bench:SECTION -->`` and
    ``<!-- /bench:SECTION -->`` with a Markdown table of ``rows`` (columns
    figure, measured, target), then one line "Measured DATE with
    ``bench/SCRIPT``." followed by ``note``.  Everything outside the markers
    (headings, prose) is kept as written.  A section whose markers are not
    in the page yet is appended at its end under the heading ``## TITLE``.
    It also rewrites the machine line between ``<!-- bench:machine -->`` and
    ``<!-- /bench:machine -->`` (see ``machine()``), and if that machine is
    not the one the page named before, warns on stderr that the other
    sections were measured elsewhere and need their scripts rerun.

    section : str of ``[a-z0-9_-]``, e.g. "render", "shadows", "volumes",
        "export" (the sections the page has today; bench_shadows.py owns
        "shadows").
    rows : iterable of (figure, measured, target); each a str (other
        objects are formatted with ``str``); target may be None or "" where
        there is none.  "|" and newlines are escaped, so any text is safe.
    note : str or None, one paragraph printed under the table (how many
        repeats, medians or best of, what a figure includes).
    script : str or None, the script's file name, shown in the "Measured"
        line; default: the running script's (``sys.argv[0]``).
    title : str or None, the heading of a section that is new to the page
        (default: ``section``); an existing section keeps its heading.
    path : the Markdown file; default ``docs/benchmarks.md`` of this checkout.

``machine()`` -> str
    One line naming the machine: CPU model, logical cores, memory, OS,
    Python and numpy versions, e.g. "AMD EPYC, 2 cores, 23.5 GiB,
    Linux (Debian GNU/Linux 12 (bookworm)), Python 3.11.7, numpy 1.26.4".

``run_timed(fn)`` -> (result, wall seconds, CPU seconds)
    One call of ``fn()``: its result, its ``time.perf_counter`` seconds
    and its process CPU seconds (``time.process_time``: every thread's).

``median_timed(fn, repeat, warm_up=True)`` -> (wall, CPU)
    The median wall and CPU seconds of ``repeat`` calls of ``fn()``, after
    one uncounted call unless ``warm_up`` is False (caches built, pages
    faulted in).

Each bench script takes ``--no-record`` to print only and leave the page as
it is (for a quick look, or a run on a loaded machine).  ``python
bench/report.py`` prints the machine line.
"""

from __future__ import annotations

import datetime
import os
import platform
import re
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCHMARKS = os.path.join(ROOT, "docs", "benchmarks.md")

MACHINE = "machine"
_MACHINE_LINE = re.compile(r"^Machine: (?P<machine>.*); updated (?P<date>\S+) by (?P<by>.*)\.$", re.MULTILINE)
_SECTION = re.compile(r"^[a-z0-9_-]+$")


def _cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith(("model name", "hardware")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _memory():
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None
    return f"{total / 2**30:.1f} GiB"


def _os():
    """The system and its distribution or version, not the kernel build (which names a host more than an OS)."""
    name = platform.system() or "unknown OS"
    try:
        pretty = platform.freedesktop_os_release().get("PRETTY_NAME")
    except (AttributeError, OSError):
        pretty = platform.mac_ver()[0] or platform.win32_ver()[1] or None
    return f"{name} ({pretty})" if pretty else name


def _numpy():
    try:
        import numpy
    except ImportError:
        return "no numpy"
    return f"numpy {numpy.__version__}"


def machine():
    """The machine as one line: CPU model, cores, memory, OS, Python, numpy."""
    parts = [_cpu_model(), f"{os.cpu_count()} cores", _memory(), _os(),
             f"Python {platform.python_version()}", _numpy()]
    return ", ".join(p for p in parts if p)


def _cell(value):
    text = "" if value is None else str(value)
    return " ".join(text.split()).replace("|", "\\|")


def _table(rows):
    lines = ["| figure | measured | target |", "|---|---|---|"]
    for i, row in enumerate(rows):
        row = tuple(row)
        if len(row) != 3:
            raise ValueError(f"record(): row {i} has {len(row)} fields {row!r}; give (figure, measured, target), "
                             "with target None where there is none")
        lines.append("| " + " | ".join(_cell(v) for v in row) + " |")
    if len(lines) == 2:
        raise ValueError("record(): rows is empty; give at least one (figure, measured, target)")
    return "\n".join(lines)


def _markers(name):
    return f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"


def _replace(text, name, body, heading):
    """``text`` with the part between ``name``'s markers set to ``body``."""
    start, end = _markers(name)
    i, j = text.find(start), text.find(end)
    if (i < 0) != (j < 0) or j < i:
        raise ValueError(f"docs/benchmarks.md: the markers {start} and {end} must both be there, in this order; "
                         "restore the missing one or delete both")
    block = f"{start}\n{body}\n{end}"
    if i < 0:
        return text.rstrip("\n") + f"\n\n{heading}\n\n{block}\n"
    return text[:i] + block + text[j + len(end):]


def _sections(text):
    return re.findall(r"<!-- bench:([a-z0-9_-]+) -->", text)


def record(section, rows, note=None, *, script=None, title=None, path=BENCHMARKS):
    """Rewrite ``section`` of ``path`` with a table of ``rows``; refresh the machine line.

    See the module docstring for the arguments.  Returns the path written.
    """
    if not isinstance(section, str) or not _SECTION.match(section) or section == MACHINE:
        raise ValueError(f"record(): section {section!r} must be a name of a-z, 0-9, '_' and '-', "
                         f"and not {MACHINE!r}, e.g. 'render'")
    script = os.path.basename(script or sys.argv[0] or "?")
    today = datetime.date.today().isoformat()
    body = _table(rows) + f"\n\nMeasured {today} with `bench/{script}`."
    if note:
        body += " " + " ".join(str(note).split())
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            text = f.read()
    else:
        text = "# Benchmarks\n"

    here = machine()
    old = _MACHINE_LINE.search(text)
    if old and old.group("machine") != here:
        others = [s for s in _sections(text) if s not in (MACHINE, section)]
        if others:
            print(f"bench/report.py: this machine ({here}) is not the one {os.path.basename(path)} names "
                  f"({old.group('machine')}); its other sections ({', '.join(others)}) were measured there: "
                  "rerun their scripts so the page names one machine", file=sys.stderr)

    start, _ = _markers(MACHINE)
    if start not in text:   # the machine line goes under the title
        head, sep, rest = text.partition("\n")
        text = head + sep + "\n" + start + "\n" + _markers(MACHINE)[1] + "\n" + rest
    text = _replace(text, MACHINE, f"Machine: {here}; updated {today} by `bench/{script}`.", "")
    text = _replace(text, section, body, f"## {title or section}")
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return path



def run_timed(fn):
    """(``fn()``, wall seconds, process CPU seconds) of one call (module docstring)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def median_timed(fn, repeat, warm_up=True):
    """(median wall seconds, median CPU seconds) of ``repeat`` calls of ``fn()`` (module docstring)."""
    if warm_up:
        fn()
    runs = [run_timed(fn)[1:] for _ in range(repeat)]
    return statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs)


if __name__ == "__main__":
    print(machine())
