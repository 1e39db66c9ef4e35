"""Progress lines: a bar on a terminal, a few plain lines in a log."""

import io

import pytest


from gsvloc.progress import Progress, progress

pytestmark = pytest.mark.unit


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_one_line_per_tenth_and_one_at_the_end():
    log = io.StringIO()
    assert list(progress(range(1000), "frames", "frame", stream=log)) == list(range(1000))
    lines = log.getvalue().splitlines()
    assert len(lines) == 10  # 10 %, ..., 90 %, done
    assert lines[0].startswith("frames: 10 % (100/1000 frame")
    assert lines[-1].startswith("frames: done (1000/1000 frame")
    assert "\r" not in log.getvalue()


def test_a_run_that_stops_early_says_how_far_it_got():
    log = io.StringIO()
    for i in progress(range(100), "table", "frame", stream=log):
        if i == 4:
            break
    lines = log.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("table: stopped (4/100 frame")  # the fifth was not finished


def test_a_terminal_gets_a_tqdm_bar():
    tty = _Terminal()
    with Progress(50, "panoramas", "img", stream=tty) as bar:
        for _ in range(50):
            bar.update()
    assert "\r" in tty.getvalue() and "panoramas" in tty.getvalue()


def test_disabled_writes_nothing_and_bad_steps_are_refused():
    log = io.StringIO()
    assert sum(progress(range(10), "x", enabled=False, stream=log)) == 45
    assert log.getvalue() == ""
    with pytest.raises(ValueError, match="every_percent"):
        Progress(10, "x", every_percent=0)


def test_an_unknown_total_reports_only_the_end():
    log = io.StringIO()
    list(progress(iter(range(30)), "import", "row", stream=log))
    assert log.getvalue().splitlines() == ["import: stopped (30 row, " + log.getvalue().split(", ")[-1].strip()]
