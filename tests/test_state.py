"""The process state helpers (`vpq_jax._state`): per-object caches, token registries and
the garbage-collector pause."""

from __future__ import annotations

import gc
import threading
import weakref

import pytest

from vpq_jax._state import PerObject, Tokens, gc_paused


class _Key:
    """Hashes by identity, weakly referenceable (as `Mesh`)."""


def test_per_object_builds_once_and_forgets_with_the_object() -> None:
    cache: PerObject[_Key, list] = PerObject()
    calls = []
    a = _Key()
    first = cache.get(a, lambda k: calls.append(1) or [len(calls)])
    assert cache.get(a, lambda k: calls.append(1) or []) is first and len(calls) == 1
    assert a in cache and len(cache) == 1
    del a
    gc.collect()
    assert len(cache) == 0  # dropped with its object: no value for a later object


def test_per_object_pop() -> None:
    cache: PerObject[_Key, int] = PerObject()
    a = _Key()
    assert cache.pop(a) is None and cache.pop(a, 5) == 5
    cache.get(a, lambda k: 1)
    assert cache.pop(a) == 1 and a not in cache


def test_tokens_are_stable_bounded_and_first_in_first_out() -> None:
    reg: Tokens[str] = Tokens(limit=2)
    a, b, c = [1.5], [2.5], [3.5]
    ta = reg.token((a,), lambda: "a")
    assert reg.token((a,), lambda: "not again") == ta and reg[ta] == "a"
    tb = reg.token((a, b), lambda: "ab")  # a tuple of objects is one key, in order
    assert tb != ta and reg.token((b, a), lambda: "ba") not in (ta, tb)
    assert len(reg) == 2
    with pytest.raises(KeyError):
        reg[ta]  # the oldest was dropped
    assert reg[reg.token((c,), lambda: "c")] == "c" and len(reg) == 2


def test_tokens_hold_their_keys_while_registered() -> None:
    reg: Tokens[int] = Tokens(limit=1)
    key = _Key()
    alive = weakref.ref(key)
    token = reg.token((key,), lambda: 7)
    del key
    gc.collect()
    # the key object lives as long as its entry: no new object can take its id
    assert alive() is not None and reg[token] == 7
    reg.token((_Key(),), lambda: 8)  # drops the first entry, and with it its key
    gc.collect()
    assert alive() is None
    with pytest.raises(ValueError, match="limit must be at least 1"):
        Tokens(0)


def test_tokens_drop_forgets_an_entry_and_frees_its_keys() -> None:
    reg: Tokens[int] = Tokens(limit=4)
    key, other = _Key(), _Key()
    alive = weakref.ref(key)
    token = reg.token((key,), lambda: 7)
    kept = reg.token((other,), lambda: 8)
    reg.drop((key,))
    reg.drop((key,))  # dropping what is not registered is a no-op
    del key
    gc.collect()
    assert alive() is None and len(reg) == 1 and reg[kept] == 8
    with pytest.raises(KeyError):
        reg[token]


def test_gc_paused_nests_and_restores() -> None:
    was = gc.isenabled()
    gc.enable()
    try:
        with gc_paused():
            assert not gc.isenabled()
            with gc_paused():
                assert not gc.isenabled()
            assert not gc.isenabled()  # the outer pause still runs
        assert gc.isenabled()
        gc.disable()
        with gc_paused():
            pass
        assert not gc.isenabled()  # off before the pause: left off
    finally:
        (gc.enable if was else gc.disable)()


def test_gc_paused_across_threads() -> None:
    gc.enable()
    inside, release = threading.Event(), threading.Event()

    def hold() -> None:
        with gc_paused():
            inside.set()
            release.wait()

    t = threading.Thread(target=hold)
    t.start()
    inside.wait()
    with gc_paused():
        pass
    assert not gc.isenabled()  # the thread's pause has not ended
    release.set()
    t.join()
    assert gc.isenabled()


def test_the_vpq_process_collects_rarely_and_runs_blas_on_one_thread() -> None:
    """What ``vpq`` sets up for its own process, seen from a fresh one: importing the
    command line sets OpenBLAS to one thread before numpy loads it (unless the
    environment says otherwise), and `collect_rarely` leaves 30k new cycles of objects
    to one collection pass of the first generation where Python's defaults run ~40."""
    import os
    import subprocess
    import sys

    code = """
import gc, os
import vpq_jax._cli
import numpy
from vpq_jax._state import COMMAND_GC_THRESHOLD, collect_rarely
passes = []
gc.callbacks.append(lambda phase, info: phase == "start" and passes.append(info["generation"]))
def churn():
    passes.clear()
    for _ in range(30_000):
        a = []; a.append(a)  # a cycle only the collector frees
    return len(passes)
before = churn()
collect_rarely()
after = churn()
tuned = gc.get_threshold()[0] == COMMAND_GC_THRESHOLD
print(os.environ["OPENBLAS_NUM_THREADS"], before, after, tuned)
"""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    assert out[0] == "1"
    assert int(out[1]) >= 30 and int(out[2]) <= 1 and out[3] == "True", out
    env["OPENBLAS_NUM_THREADS"] = "2"  # the user's setting stands
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    assert out[0] == "2"


def test_a_finished_vpq_process_ends_without_the_teardown() -> None:
    """``main`` run as the process's command (no ``argv``) ends the process itself once
    stdout and stderr are flushed (`_main._flushed`): an atexit handler never runs, the
    line after ``main()`` is never reached, and the JSON it printed into a pipe arrives
    whole, with the command's exit status (0, and 2 for bad input)."""
    import json
    import subprocess
    import sys

    code = """
import atexit, sys
atexit.register(lambda: print("teardown ran", file=sys.stderr))
sys.argv = ["vpq", "measure", "demo:blocks", "--eye=3,1,2", "--resolution", "64"] + sys.argv[1:]
from vpq_jax._cli._main import main
main()
print("after main")
"""
    run = [sys.executable, "-c", code]
    out = subprocess.run([*run, "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "teardown ran" not in out.stderr and "after main" not in out.stdout
    assert json.loads(out.stdout)["entropy"] > 0
    bad = subprocess.run([*run, "--fov", "-1"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.startswith("vpq: error:"), bad.stderr
    assert "teardown ran" not in bad.stderr


def test_pyplot_imports_in_the_background_on_agg() -> None:
    """`_plot._common.import_in_background` (what ``vpq best-view`` starts once its model
    is built) loads pyplot on the Agg backend in a thread of its own, the foreground
    importing nothing of matplotlib, from a fresh process."""
    import subprocess
    import sys

    code = """
import sys, threading, time
from vpq_jax._plot._common import import_in_background
assert "matplotlib" not in sys.modules
import_in_background()
names = [t.name for t in threading.enumerate()]
def loading():
    return any(t.name == "vpq-pyplot" for t in threading.enumerate())
for _ in range(600):
    if "matplotlib.lines" in sys.modules and not loading():
        break
    time.sleep(0.05)
import matplotlib
print("vpq-pyplot" in names, "matplotlib.pyplot" in sys.modules, matplotlib.get_backend().lower())
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout.split()
    assert out == ["True", "True", "agg"], out
