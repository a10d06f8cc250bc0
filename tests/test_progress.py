"""Progress output of long runs (lrgp_torchrl.training.progress): elapsed and remaining time in
plain lines and in the log file, a tqdm bar on a terminal, nothing with mode "none"."""
import io

from lrgp_torchrl.training import progress as progress_module
from lrgp_torchrl.training.progress import Progress, format_duration


def test_format_duration_writes_minutes_hours_and_unknown():
    assert format_duration(0) == "0:00"
    assert format_duration(61.4) == "1:01"
    assert format_duration(3725) == "1:02:05"
    for unknown in (float("nan"), float("inf"), -1.0):
        assert format_duration(unknown) == "?"


def _clock(monkeypatch, times):
    it = iter(times)
    monkeypatch.setattr(progress_module.time, "perf_counter", lambda: next(it))


def test_lines_give_rate_elapsed_and_time_left_and_go_to_the_log_file(tmp_path, monkeypatch):
    _clock(monkeypatch, [100.0, 110.0, 130.0, 140.0])  # start, then three updates
    out, log = io.StringIO(), tmp_path / "train.log"
    p = Progress(100, "lines", every=25, stream=out, log_file=log)
    p.update(25, test_success=0.5)   # 25 episodes in 10 s: 75 left at 2.5 ep/s -> 30 s
    p.update(30)                     # not due (every 25): no line
    p.update(50)                     # 50 in 40 s: 50 left at 1.25 ep/s -> 40 s
    lines = out.getvalue().splitlines()
    assert lines == ["episode 25/100 2.5 ep/s elapsed 0:10 left 0:30 test_success=0.5",
                     "episode 50/100 1.2 ep/s elapsed 0:40 left 0:40 "]
    logged = log.read_text().splitlines()
    assert len(logged) == 2 and logged[0].endswith(lines[0]) and logged[0].startswith("[")


def test_a_run_that_ends_past_its_total_has_nothing_left(monkeypatch):
    # with parallel episodes the last tick can end a few episodes more than asked for
    _clock(monkeypatch, [0.0, 10.0])
    out = io.StringIO()
    Progress(256, "lines", every=64, stream=out).update(261)
    assert "episode 261/256" in out.getvalue() and "left 0:00" in out.getvalue()


def test_a_resumed_run_counts_its_rate_from_where_it_resumed(monkeypatch):
    _clock(monkeypatch, [0.0, 10.0])
    out = io.StringIO()
    Progress(200, "lines", every=10, stream=out, start_episode=100).update(120)  # 20 in 10 s: 80 left -> 40 s
    assert out.getvalue().startswith("episode 120/200 2.0 ep/s elapsed 0:10 left 0:40")


def test_bar_mode_draws_a_tqdm_bar_and_none_prints_nothing(tmp_path):
    out = io.StringIO()
    p = Progress(10, "bar", stream=out)
    p.update(5, train_success=0.25)
    p.close()
    text = out.getvalue()
    assert "5/10" in text and "train_success=0.25" in text
    quiet, log = io.StringIO(), tmp_path / "train.log"
    q = Progress(10, "none", every=5, stream=quiet, log_file=log)
    q.update(5)
    q.close()
    assert quiet.getvalue() == "" and "episode 5/10" in log.read_text()  # the log file still gets its line


def test_log_lines_print_above_the_bar_and_the_console_handler_comes_back(monkeypatch):
    """A console log line while the bar is up (the compiled updates' first build says so) gets
    its own line instead of running into the bar's; closing the bar restores the handlers."""
    import logging
    import sys

    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    root = logging.getLogger()
    handler = logging.StreamHandler(sys.stderr)
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    try:
        p = Progress(10, "bar", stream=err)
        p.update(3)
        logging.getLogger("lrgp_torchrl.test").info("compiling something")
        assert handler not in root.handlers  # redirected through tqdm.write meanwhile
        p.close()
        assert handler in root.handlers
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
    lines = [line for line in err.getvalue().replace("\r", "\n").split("\n") if "compiling something" in line]
    assert lines == ["compiling something"], err.getvalue()


def test_time_left_follows_the_recent_rate_not_the_average(monkeypatch):
    """A slow start (the first updates compiling) leaves the estimate once it is out of the window."""
    # start at 0; 25 episodes by 20 s (a slow start), then 25 more every 2 s
    _clock(monkeypatch, [0.0, 20.0, 22.0, 24.0, 26.0])
    out = io.StringIO()
    p = Progress(200, "lines", every=25, stream=out, eta_window=2)
    for episode in (25, 50, 75, 100):
        p.update(episode)
    lines = out.getvalue().splitlines()
    # the rate over the last 2 intervals between lines: line 1: 25 in 20 s, 175 left at 1.25 ep/s =
    # 140 s; line 2: (0 s, 0)-(22 s, 50), 66 s; line 3: (20, 25)-(24, 75), 12.5 ep/s, 10 s; line 4: 8 s
    assert [line.split(" left ")[1].split()[0] for line in lines] == ["2:20", "1:06", "0:10", "0:08"]
    assert lines[-1].startswith("episode 100/200 3.8 ep/s elapsed 0:26")  # the rate shown is the run's average
