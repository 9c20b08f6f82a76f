"""Progress of the long commands: plain lines where stderr is no terminal (at most one a second,
the last always), a tqdm bar on one, nothing when quiet; timed by a clock the test steps."""

import io

from wmr_control.cli.progress import Progress


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_plain_lines_at_most_every_second_and_always_the_last():
    clock, out = Clock(), io.StringIO()
    bar = Progress(10, "runs", "sweep", stream=out, clock=clock, terminal=False)
    clock.now += 0.5
    bar.update_to(1)
    assert out.getvalue() == ""  # half a second: no line yet
    clock.now += 0.7
    bar.update_to(2)
    assert out.getvalue() == "  sweep: 2/10 runs (20.0 %), 1.67 runs/s, 5 s left\n"
    clock.now += 0.1
    bar.update_to(10)  # the end is always reported
    assert out.getvalue().splitlines()[-1] == "  sweep: 10/10 runs (100.0 %), 7.69 runs/s, 0 s left"
    bar.close()


def test_closing_says_what_was_done_last():
    """A run whose last report came within the second (a simulation reports every 10 %, its
    last one short of the end) still ends with a line saying how far it got."""
    clock, out = Clock(), io.StringIO()
    bar = Progress(12000, "runs", "sweep", stream=out, clock=clock, terminal=False)
    clock.now += 1.0
    bar.update_to(6000)
    clock.now += 0.5
    bar.update_to(10800)
    assert len(out.getvalue().splitlines()) == 1
    bar.close()
    assert out.getvalue().splitlines()[-1] == (
        "  sweep: 10800/12000 runs (90.0 %), 7.2e+03 runs/s, 0 s left")
    bar.close()  # once
    assert len(out.getvalue().splitlines()) == 2


def test_fraction_reports_a_share_of_the_total():
    clock, out = Clock(), io.StringIO()
    bar = Progress(360, "s", "simulate lemniscate", stream=out, clock=clock, terminal=False)
    clock.now += 2.0
    bar.fraction(0.5)
    assert out.getvalue() == "  simulate lemniscate: 180/360 s (50.0 %), 90 s/s, 2 s left\n"


def test_quiet_writes_nothing():
    clock, out = Clock(), io.StringIO()
    with Progress(5, "frames", "animate", stream=out, clock=clock, quiet=True,
                  terminal=True) as bar:
        clock.now += 5
        bar.update_to(5)
    assert out.getvalue() == ""


def test_a_terminal_gets_a_bar_with_rate_and_time_left():
    out = io.StringIO()
    with Progress(4, "runs", "sweep", stream=out, terminal=True) as bar:
        for done in range(1, 5):
            bar.update_to(done)
    text = out.getvalue()
    assert "\r" in text  # redrawn in place
    last = text.split("\r")[-1]
    assert last.startswith("sweep: 100%") and "4/4 runs" in last and "runs/s" in last


def test_a_count_without_a_total():
    """``wmr record`` runs until stopped: the count, its rate and the time so far."""
    clock, out = Clock(), io.StringIO()
    bar = Progress(None, "messages", "record", stream=out, clock=clock, terminal=False)
    clock.now += 2.0
    bar.update_to(1200)
    assert out.getvalue() == "  record: 1200 messages, 600 messages/s, 2 s so far\n"
    clock.now += 0.5
    bar.update_to(1500)  # within the second: no line
    bar.close()
    assert out.getvalue().splitlines()[-1] == "  record: 1500 messages, 600 messages/s, 2 s so far"
    term = io.StringIO()
    with Progress(None, "messages", "record", stream=term, terminal=True) as counter:
        counter.update_to(7)
    assert term.getvalue().split("\r")[-1].startswith("record: 7 messages [")
