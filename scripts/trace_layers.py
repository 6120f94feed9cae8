"""Walk one ``hbao-ref ao`` run through the modules of hbao_ref and count how often it climbs back up.

Runs ``hbao_ref.cli.main(["ao", ...])`` in this process under ``sys.setprofile`` (Python calls and
returns; C functions are not rooms) and reads the sequence of hbao_ref modules the run is in, one entry
per change of module (frames outside hbao_ref, such as NumPy's, are looked through). It prints:

- stays: entries of that sequence (a stay is a maximal run of the walk inside one module), and the
  number of distinct modules. A loop is read once (a function called again by the same running
  frame, for the next tile, row or band, is not followed again), and the decorator wrappers of
  ``_errstate`` and ``_compat`` are looked through;
- climbs back up: calls into a module that is already on the call stack below the caller (the walk
  had left it going down and comes back into it by a call, not by returning), such as a library
  module calling the command line;
- callbacks, apart: calls of a closure or lambda that a module passed down (the tile function that
  ``tiles.run_tiles`` hands to ``parallel.run_parallel``); the walk inside one starts afresh;
- calls up the layers: calls from a module into a module of a higher layer of the ``layers`` contract
  in pyproject.toml (docs/architecture.md), each (caller module, callee function) once;
- re-entries: calls into a module whose frames had all returned (a room left, and entered again).

docs/architecture.md quotes the numbers. The default run is the bundled bunny scene at 1 worker:

    python scripts/trace_layers.py                  # PYTHONPATH=src, or an installed hbao_ref
    python scripts/trace_layers.py --show           # also the walk, one stay a line
    python scripts/trace_layers.py -- --depth d.exr --camera c.json --radius 0.5   # other ao arguments
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def layer_of_modules(pyproject: Path) -> dict[str, int]:
    """Module tail -> layer index (0 = bottom) from the layers contract of ``pyproject``."""
    conf = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    contracts = conf.get("tool", {}).get("importlinter", {}).get("contracts", [])
    layers = next((c["layers"] for c in contracts if c.get("type") == "layers"), [])
    out = {}
    for i, line in enumerate(reversed(layers)):
        for part in line.replace(":", "|").split("|"):
            out[part.strip().strip("()")] = i
    return out


#: Decorator wrappers the walk looks through (they hold no step of the computation).
WRAPPERS = {("hbao_ref._errstate", "own_errstate.<locals>.wrapper"),
            ("hbao_ref._compat", "keyword_only_options.<locals>.wrapper")}


def module_of(frame) -> str | None:
    """The hbao_ref module a frame runs in (``hbao_ref.io.exr``), or None (outside hbao_ref, or a wrapper)."""
    name = frame.f_globals.get("__name__", "")
    if not (name == "hbao_ref" or name.startswith("hbao_ref.")):
        return None
    if (name, frame.f_code.co_qualname) in WRAPPERS:
        return None
    return name


def trace(argv: list[str]):
    """The walk of ``hbao-ref <argv>``: ``(calls, exit code)``.

    ``calls`` is the list of ``(depth, caller module, callee module, callee qualname)`` of the calls
    between hbao_ref's functions, in order. A loop is read once: a function called again from the same
    running frame (the next tile, row or sample) is not followed again, nor anything below it.
    """
    from hbao_ref.cli import main

    calls = []
    stack = []  # (frame id, module, set of the code objects it has called, followed?)

    def profile(frame, event, arg):
        if event not in ("call", "return"):
            return
        mod = module_of(frame)
        if mod is None:
            return
        if event == "call":
            parent = stack[-1] if stack else None
            follow = parent is None or (parent[3] and frame.f_code not in parent[2])
            if parent is not None:
                parent[2].add(frame.f_code)
            if follow and parent is not None:
                calls.append((len(stack), parent[1], mod, frame.f_code.co_qualname))
            stack.append((id(frame), mod, set(), follow))
        elif stack and stack[-1][0] == id(frame):
            stack.pop()

    sys.setprofile(profile)
    try:
        rc = main(argv)
    finally:
        sys.setprofile(None)
    return calls, rc


def is_callback(caller: str, mod: str, name: str) -> bool:
    """A call of a function that was passed down (a closure or a lambda of another module)."""
    return mod != caller and "<locals>" in name and not name.startswith("__create_fn__")  # not a dataclass's


def count(calls, layers: dict[str, int]):
    """The counts of the module docstring, the walk (one module per stay), the climbs and the upward calls.

    A callback (a closure passed down and called by a lower module: the tile function that
    ``tiles.run_tiles`` hands to ``parallel``) is counted apart; the walk inside it starts afresh, so
    that its own calls down are not read as climbs back into the modules below the callback.
    """
    walk = ["hbao_ref.cli"]
    path: list[tuple[str, bool]] = [("hbao_ref.cli", True)]  # open calls: (module, starts a callback's walk)
    seen = {"hbao_ref.cli"}
    climbs, callbacks, reentries, up = [], [], [], set()

    def layer(m):
        parts = m.split(".")
        return layers.get(parts[1] if len(parts) > 1 else "__init__")

    for depth, caller, mod, name in calls:
        del path[depth:]  # returned from everything deeper than this call's caller
        if walk[-1] != caller:
            walk.append(caller)  # a return into the caller
        callback = is_callback(caller, mod, name)
        if mod != caller:
            walk.append(mod)
            start = max(i for i, (_, fresh) in enumerate(path) if fresh)
            here = f"{caller} -> {mod}.{name}"
            if callback:
                callbacks.append(here)
            elif mod in {m for m, _ in path[start:]}:
                climbs.append(here)
            elif mod in seen:
                reentries.append(here)
            lc, lm = layer(caller), layer(mod)
            if not callback and lc is not None and lm is not None and lm > lc:
                up.add(here)
        path.append((mod, callback))
        seen.add(mod)
    counts = dict(stays=len(walk), modules=len(set(walk)), climbs_back_up=len(climbs),
                  calls_up_the_layers=len(up), reentries=len(reentries), callbacks=len(callbacks))
    return counts, walk, climbs + [f"(callback) {c}" for c in callbacks], sorted(up)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--show", action="store_true", help="print the walk, one stay a line, and the upward calls")
    ap.add_argument("ao_args", nargs="*", help="arguments of hbao-ref ao after '--' (default: the bunny scene)")
    args = ap.parse_args(argv)
    layers = layer_of_modules(ROOT / "pyproject.toml")
    with tempfile.TemporaryDirectory() as tmp:
        ao_args = args.ao_args or ["--depth", str(ROOT / "data/bunny/depth.exr"), "--camera",
                                   str(ROOT / "data/bunny/camera.json"), "--radius", "0.25", "--workers", "1"]
        argv = ["ao", *ao_args, "-o", str(Path(tmp) / "ao.exr")]
        from hbao_ref.cli import main as cli_main

        rc = cli_main(argv)  # once untraced: every module imported, every cache warm
        calls, rc = trace(argv) if rc == 0 else ([], rc)
    if rc:
        print(f"hbao-ref ao exited {rc}", file=sys.stderr)
        return rc
    counts, walk, climbs, up = count(calls, layers)
    if args.show:
        for m in walk:
            print("  ", m)
        for c in climbs:
            print("climb back up:", c)
        for c in up:
            print("call up the layers:", c)
    print(" ".join(f"{k}={v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
