"""The progress bar shared by training, fitting and the data store."""

from __future__ import annotations

import io
import re

from hoikit.jobs import ProgressBar, format_duration


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_advance_on_a_file_prints_a_line_per_tenth_even_when_it_jumps():
    out = io.StringIO()
    bar = ProgressBar(100, stream=out, label="dataset")
    for n in (7, 7, 30, 1, 55):  # 7, 14, 44, 45, 100 done: past 10, 40 (30 too), 100
        bar.advance(n, extra=f"after {n}")
    bar.close()
    lines = out.getvalue().splitlines()
    assert [re.search(r"\] (\d+)/100", x).group(1) for x in lines] == ["14", "44", "100"]
    assert lines[0].startswith("dataset [##------------------] 14/100 | ")
    assert lines[-1].endswith("ETA 0s | after 55") and "samples/s" in lines[-1]
    assert "\r" not in out.getvalue()


def test_advance_rate_is_the_mean_since_start_and_drives_the_eta(monkeypatch):
    import hoikit.jobs.progress as progress

    t = [100.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: t[0])
    bar = ProgressBar(40, start=10, stream=io.StringIO(), unit="shards")
    t[0] = 104.0
    bar.advance(2)  # 2 units in 4 s since the bar was made: 0.5/s, 28 left
    assert bar.samples_per_s == 0.5 and bar.step_s == 2.0
    assert bar.line(12).endswith("12/40 | 0.5 shards/s | ETA 56s")


def test_a_terminal_redraws_in_place_and_ends_the_line():
    out = _Tty()
    bar = ProgressBar(3, stream=out, min_interval_s=0.0, label="fit", unit="rays")
    for i in range(1, 4):
        bar.update(i, {"loss": 1.0 / i}, step_s=0.5, samples_per_s=2000.0)
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and "3/3 loss=" in text and "2000 rays/s" in text


def test_a_disabled_or_empty_bar_writes_nothing():
    for bar in (ProgressBar(10, stream=io.StringIO(), enabled=False), ProgressBar(0, stream=io.StringIO())):
        bar.advance(5)
        bar.update(5, {"a": 1.0}, 0.1, 10.0)
        bar.close()
        assert bar.stream.getvalue() == ""


def test_format_duration():
    assert [format_duration(s) for s in (0.4, 59.6, 187, 3725, float("nan"))] == ["0s", "1m00s", "3m07s", "1h02m", "?"]


def test_a_message_goes_above_the_bar():
    out = _Tty()
    bar = ProgressBar(4, stream=out, min_interval_s=0.0, label="predict", unit="images")
    bar.advance(1, "a.jpg")
    bar.message("hoikit: skipped b.jpg")
    text = out.getvalue()
    assert text.split("\r\x1b[K")[-1].startswith("hoikit: skipped b.jpg\npredict [#####") and text.endswith("| a.jpg")
    quiet = ProgressBar(4, stream=io.StringIO(), enabled=False)
    quiet.message("hoikit: note")
    assert quiet.stream.getvalue() == "hoikit: note\n"
