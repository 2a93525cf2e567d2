"""Progress lines: done/total, rate and ETA computed from a fake clock, one line per finished
piece, heartbeats while waiting, and a last line with the total time."""

from __future__ import annotations

import threading

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.progress import Progress, duration, figures


def test_figures_of_a_quarter_done() -> None:
    # 2,500 of 10,000 steps in 5 s: 500 steps/s, 7,500 left -> 15 s
    assert figures(2_500, 10_000, 5.0, "steps") == "2,500/10,000 steps (25%), 500 steps/s, ETA 15 s"
    assert figures(0, 10, 3.0, "runs").endswith("ETA ?")  # no rate yet


@given(
    st.integers(1, 10**7),
    st.floats(0.01, 1.0),
    st.floats(0.1, 10**5),
)
def test_the_eta_is_the_rest_at_the_mean_rate(total: int, frac: float, elapsed: float) -> None:
    done = max(1, int(total * frac))
    eta = figures(done, total, elapsed, "steps").split("ETA ")[1]
    assert eta == duration((total - done) * elapsed / done)


def test_a_resumed_run_counts_only_this_sessions_work_in_the_rate() -> None:
    assert figures(600, 1_000, 10.0, "steps", initial=500) == (
        "600/1,000 steps (60%), 10 steps/s, ETA 40 s"
    )


def test_durations_read_as_a_person_would() -> None:
    assert [duration(s) for s in (0.4, 59, 61, 3599, 3600 + 7 * 60 + 30)] == [
        "0 s",
        "59 s",
        "1 min 01 s",
        "59 min 59 s",
        "1 h 07 min",
    ]


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_lines_off_a_terminal_finished_pieces_and_total_time() -> None:
    clock, lines = Clock(), []
    with Progress(
        "bench", 4, "benchmarks", terminal=False, emit=lines.append, heartbeat_s=0, clock=clock
    ) as p:
        clock.t += 10.0
        p.advance(1)
        p.finished("bench_env finished")
        clock.t += 10.0
        p.update_to(2)
        p.finished("bench_pi finished")
    assert lines == [
        "[bench] bench_env finished; 1/4 benchmarks (25%), 0.1 benchmarks/s, ETA 30 s",
        "[bench] bench_pi finished; 2/4 benchmarks (50%), 0.1 benchmarks/s, ETA 20 s",
        "[bench] done: 2/4 benchmarks in 20 s",
    ]


def test_an_interrupted_command_says_it_stopped() -> None:
    lines: list[str] = []
    with (
        pytest.raises(KeyboardInterrupt),
        Progress("train", 10, "steps", terminal=False, emit=lines.append, heartbeat_s=0),
    ):
        raise KeyboardInterrupt
    assert lines[-1].startswith("[train] stopped: 0/10 steps in ")


def test_heartbeats_while_nothing_finishes() -> None:
    lines: list[str] = []
    beat = threading.Event()

    def emit(line: str) -> None:
        lines.append(line)
        beat.set()

    with Progress(
        "verify",
        8,
        "episodes",
        terminal=False,
        emit=emit,
        heartbeat_s=0.01,
        detail=lambda: "worker 0: 1 batch",
    ) as p:
        p.update_to(2)
        assert beat.wait(5.0)
    heartbeat = lines[0]
    assert heartbeat.startswith("[verify] ") and "2/8 episodes (25%)" in heartbeat
    assert "ETA" in heartbeat and heartbeat.endswith("; worker 0: 1 batch")
    assert lines[-1].startswith("[verify] done: 2/8 episodes in ")


def test_disabled_progress_prints_nothing() -> None:
    lines: list[str] = []
    with Progress("x", 1, "steps", terminal=False, emit=lines.append, enabled=False) as p:
        p.advance(1)
        p.finished("y")
    assert lines == []
