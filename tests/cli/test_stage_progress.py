"""reach demo's and reach ablate's progress: a bar per stage with rate and time left, and
messages that go between the bars' lines, never inside them."""

import io

from reach.cli.stage_progress import StageProgress


def test_one_bar_per_stage_with_rate_and_time_left_and_messages_between():
    out = io.StringIO()
    now = [0.0]  # a clock the test advances: a take or an iteration every 2 s

    def clock():
        return now[0]
    with StageProgress(stream=out, tty=False, clock=clock) as bars:
        bars.message("[capture] simulating 20 takes")
        for k in range(1, 21):
            now[0] += 2.0
            bars.step("capture", k, 20, "takes")
        bars.message("[train] training")
        for i in range(1, 101):
            now[0] += 2.0
            bars.step("train", i, 100, "iterations")
            if i == 50:
                bars.message("checkpoint saved")
    lines = out.getvalue().splitlines()
    assert lines[0] == "[capture] simulating 20 takes"
    capture = [line for line in lines if line.startswith("capture: ")]
    train = [line for line in lines if line.startswith("train: ")]
    # Every 5 %: each of the 20 takes; the first iteration, then every 5th of the 100.
    assert len(capture) == 20 and len(train) == 21
    assert capture[-1].startswith("capture: 100% 20/20 takes")
    assert train[10].startswith("train: 50% 50/100 iterations")
    assert all("elapsed" in line for line in capture + train)
    # A stage's first line comes at once, too soon for a rate; every later one has time left.
    assert all("left" in line for line in capture[1:] + train[1:])
    assert "left" not in capture[0] and "left" not in train[0]
    assert lines.index("[train] training") == lines.index(capture[-1]) + 1
    assert lines.index("checkpoint saved") == lines.index(train[10]) + 1
