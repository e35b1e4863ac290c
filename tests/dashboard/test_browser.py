"""The page in a real headless Chromium (Debian's, driven by Playwright)."""

import time

import pytest

from waveman.dashboard.browser import chromium_missing, open_browser

from .harness import running, sim_robot_bridge, standin_dashboard
from .standins import FixedPipeline, LinkedSource, RobotStatePoll, ScriptedSource

pytestmark = pytest.mark.skipif(chromium_missing() is not None, reason=f"no browser: {chromium_missing()}")


@pytest.fixture(scope="module")
def browser():
    with open_browser() as ctx:
        yield ctx


class Console:
    """Console errors and uncaught exceptions of a page."""

    def __init__(self, page):
        self.errors = []
        page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        page.on("pageerror", lambda e: self.errors.append(str(e)))


def open_page(browser, base):
    page = browser.new_page()
    console = Console(page)
    page.goto(f"http://{base}/")
    return page, console


def test_page_loads_without_errors_and_shows_points_and_a_decision_within_3_s_of_the_first_gesture(browser, tmp_path):
    first_gesture_s = 1.0
    src = ScriptedSource(events=[(first_gesture_s, 1.0), (4.0, 1.0)], distance_m=2.0, azimuth_deg=45.0)
    t_start = time.monotonic()
    with running(standin_dashboard(source=src, pipeline=FixedPipeline("swipe_left", 0.8), tmp_path=tmp_path)) \
            as (base, dash, errors):
        page, console = open_page(browser, base)
        page.wait_for_function("window.waveman.frame && window.waveman.frame.n > 0", timeout=3000)
        page.wait_for_function("window.waveman.stats.decisions > 0", timeout=(first_gesture_s + 3.0) * 1e3)
        after_gesture_s = time.monotonic() - t_start - first_gesture_s
        assert after_gesture_s < 3.0
        assert page.inner_text("#decision-label") == "swipe_left"
        assert page.inner_text("#decision-confidence") == "confidence 80.0%"
        assert "2.0" in page.inner_text("#user-pos") or "1.9" in page.inner_text("#user-pos")
        assert int(page.inner_text("#frame-points")) == 30
        assert page.inner_text("#conn") == "live"
        # the top-down view has drawn the points: pixels of the point colours inside the P2 corner
        drawn = page.evaluate("""() => {
            const c = document.getElementById('topdown'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i] > 200 && d[i + 1] > 150 && d[i + 2] > 150) n++;
            return n; }""")
        assert drawn > 20
        page.close()
        assert not console.errors, console.errors
        assert not errors.records, errors.messages()


def test_frame_updates_keep_up_with_20_radar_frames_per_second(browser, tmp_path):
    src = ScriptedSource(events=[(0.5 + 2.0 * k, 1.0) for k in range(10)], frame_period_s=0.05, points_per_frame=60)
    with running(standin_dashboard(source=src, tmp_path=tmp_path)) as (base, dash, errors):
        page, console = open_page(browser, base)
        page.wait_for_function("window.waveman.stats.frameUpdates > 5", timeout=3000)
        cpu0 = time.process_time()
        n0, t0 = page.evaluate("[window.waveman.stats.frameUpdates, performance.now()]")
        page.wait_for_timeout(3000)
        n1, t1 = page.evaluate("[window.waveman.stats.frameUpdates, performance.now()]")
        cpu = (time.process_time() - cpu0) / ((t1 - t0) / 1e3)
        rate = (n1 - n0) / ((t1 - t0) / 1e3)
        print(f"browser frame updates: {rate:.1f}/s at 20 radar frames/s; server process (with the stand-in "
              f"source and the Playwright client) {100 * cpu:.1f}% of one core")
        assert rate >= 15.0, rate
        page.close()
        assert not console.errors, console.errors


def test_record_panel_writes_a_dataset_with_the_right_labels(browser, tmp_path):
    from waveman.io.dataset import open_dataset

    src = ScriptedSource(events=[(1.0 + 2.0 * k, 1.0) for k in range(20)], distance_m=1.5)
    with running(standin_dashboard(source=src, tmp_path=tmp_path)) as (base, dash, errors):
        page, console = open_page(browser, base)
        page.fill("input[name=out]", "my_room.h5")
        page.fill("input[name=gestures]", "wave,push")
        page.fill("input[name=repetitions]", "2")
        page.fill("input[name=participant]", "R042")
        page.fill("input[name=position_name]", "sofa")
        page.fill("input[name=countdown_s]", "0.5")
        page.click("#record-start")
        page.wait_for_function("document.getElementById('record-prompt').textContent.startsWith('perform WAVE')",
                               timeout=2000)
        redone = False
        deadline = time.monotonic() + 25
        while time.monotonic() < deadline:
            prompt = page.inner_text("#record-prompt")
            if prompt.startswith("done"):
                break
            if page.is_enabled("#record-accept"):
                if not redone:  # one redo, to check it writes nothing
                    page.click("#record-redo")
                    redone = True
                else:
                    page.click("#record-accept")
                page.wait_for_function("document.getElementById('record-accept').disabled", timeout=2000)
            page.wait_for_timeout(50)
        assert page.inner_text("#record-prompt").startswith("done: 4 repetitions saved"), page.inner_text("#record-prompt")
        ds = open_dataset(tmp_path / "my_room.h5")
        assert list(ds.meta["label"]) == ["wave", "wave", "push", "push"]
        assert set(ds.meta["participant"]) == {"R042"} and set(ds.meta["position"]) == {"sofa"}
        assert all(abs(d - 1.5) < 0.4 for d in ds.meta["distance_m"])
        page.close()
        assert not console.errors, console.errors
        assert not errors.records, errors.messages()


def test_two_tabs_reload_and_close_leave_no_errors_or_tasks(browser, tmp_path):
    with running(standin_dashboard(tmp_path=tmp_path)) as (base, dash, errors):
        a, ca = open_page(browser, base)
        b, cb = open_page(browser, base)
        # 10 s each: once, in a full test run on 2 cores, a reloaded page took over 3 s to show 4 updates
        for p in (a, b):
            p.wait_for_function("window.waveman.stats.frameUpdates > 3", timeout=10000)
        assert dash.hub.num_clients == 2
        for _ in range(3):
            a.reload()
            a.wait_for_function("window.waveman.stats.frameUpdates > 3", timeout=10000)
        n = b.evaluate("window.waveman.stats.frameUpdates")
        b.wait_for_function(f"window.waveman.stats.frameUpdates > {n + 5}", timeout=10000)  # b kept updating
        a.close()
        b.close()
        deadline = time.monotonic() + 5
        while dash.hub.num_clients and time.monotonic() < deadline:
            time.sleep(0.05)
        assert dash.hub.num_clients == 0
        assert not ca.errors and not cb.errors, (ca.errors, cb.errors)
        assert not errors.records, errors.messages()


def test_robot_panel_follows_the_sim_bridge_the_dashboard_commands(browser, tmp_path):
    """swipe_left on the page -> signed UDP -> `waveman robot --backend sim --state-http` (a subprocess)
    turns 30 deg left -> its GET /state, polled by the dashboard, shows it on the page."""
    from waveman.dashboard.robot_link import robot_state_reader
    from waveman.robot.protocol import Sender, parse_address

    key_file = tmp_path / "key"
    key_file.write_text("dashboard-test-key\n")
    src = ScriptedSource(events=[(0.8, 1.0)], distance_m=2.0)
    with sim_robot_bridge(key_file) as (udp, state_address, bridge):
        sender = Sender(udp, b"dashboard-test-key")
        try:
            # the reader `waveman dashboard --robot HOST:PORT` builds from its option
            robot = robot_state_reader(*parse_address(state_address))
            with running(standin_dashboard(source=src, pipeline=FixedPipeline("swipe_left", 0.95), tmp_path=tmp_path,
                                           sender=sender, robot_state=robot)) as (base, dash, errors):
                page, console = open_page(browser, base)
                page.wait_for_function("window.waveman.robot && window.waveman.robot.ok", timeout=3000)
                assert page.inner_text("#robot-heading") == "0\u00b0"
                assert page.inner_text("#robot-pose") == "x 0.00 m, y 0.00 m"
                page.wait_for_function("window.waveman.stats.decisions > 0", timeout=5000)
                assert "sent #" in page.inner_text("#decision-confidence")
                # the sim robot turns at 30 deg/s: 30 deg left takes 1 s, then it is idle again
                page.wait_for_function("document.getElementById('robot-heading').textContent === '30\u00b0'",
                                       timeout=4000)
                page.wait_for_function("window.waveman.robot.state.moving === false", timeout=2000)
                assert page.inner_text("#robot-action") == "idle"
                assert page.evaluate("window.waveman.robot.state") == {
                    "event": "state", "x_m": 0.0, "y_m": 0.0, "heading_deg": 30.0, "action": "idle", "moving": False}
                page.close()
                assert not console.errors, console.errors
                assert not errors.records, errors.messages()
        finally:
            sender.close()
    # the bridge executed exactly the one gesture (the dashboard's heartbeats brought its link up;
    # a watchdog stop while the test ran would have left the action "stop", not "idle")
    assert bridge.log[0]["event"] == "link" and bridge.log[0]["state"] == "up", bridge.log
    summary = bridge.log[-1]
    assert summary["event"] == "summary" and summary["actions"] == 1 and "bad_signature" not in summary, summary


SIM_SCRIPT = """\
seed = 5
duration_s = 30.0
[radar]
preset = "mercury60"
height_m = 1.3
[[events]]
at_s = 1.0
position = "P3"
participant = "S1"
gesture = "wave"
[[events]]
at_s = 5.0
position = "P2"
participant = "S2"
gesture = "push"
"""


def bundled_pipeline_or_standin():
    """The trained test model ($WAVEMAN_TEST_MODEL, else the bundled default) where one exists,
    else a stand-in that always answers wave."""
    import os

    from waveman.pipeline import Pipeline

    try:
        path = os.environ.get("WAVEMAN_TEST_MODEL")
        return (Pipeline.load(path, num_threads=1) if path else Pipeline.default(num_threads=1)), True
    except (FileNotFoundError, ValueError):
        return FixedPipeline("wave", 0.9), False


def d_label(page):
    d = page.evaluate("window.waveman.decision")
    seg = d["segment"]
    return (f"{d['label']}, predicted {d['predicted']} {100 * d['confidence']:.0f}%, {d['latency_ms']:.1f} ms; "
            f"segment {seg.get('start_s')}-{seg.get('end_s')} s of the stream, closed at {seg.get('detected_s')} s")


def test_sim_source_points_and_decision_within_3_s_of_the_first_gesture(browser, tmp_path):
    from waveman.dashboard.live import FeatureView
    from waveman.dashboard.server import Dashboard
    from waveman.io.sources import open_source
    from waveman.runtime.segment import GestureSegmenter
    from waveman.runtime.serve import Recogniser

    script = tmp_path / "room.toml"
    script.write_text(SIM_SCRIPT)
    first_gesture_s = 1.0
    pipeline, real = bundled_pipeline_or_standin()
    source = open_source(f"sim:{script}", realtime=True, seed=1)
    period = source.frame_period_s
    dash = Dashboard(lambda: source, lambda: GestureSegmenter(frame_period_s=period),
                     lambda: Recogniser(pipeline, period), features=FeatureView.for_pipeline(pipeline),
                     record_dir=tmp_path, title="sim")
    t_start = time.monotonic()
    with running(dash) as (base, dash, errors):
        page, console = open_page(browser, base)
        page.wait_for_function("window.waveman.stats.decisions > 0 && window.waveman.stats.framesReceived > 0",
                               timeout=(first_gesture_s + 3.0) * 1e3)
        after_gesture_s = time.monotonic() - t_start - first_gesture_s
        print(f"sim: first decision on the page {after_gesture_s:.2f} s after the gesture began "
              f"({'trained model' if real else 'stand-in pipeline'}: {d_label(page)})")
        assert after_gesture_s < 3.0
        d = page.evaluate("window.waveman.decision")
        assert d["spec"]["channels"] == ["DT", "XT", "ZT"] and d["spec"]["raw"]["shape"][0] == 3
        # the page shows the runtime's decision (its accuracy is the model's business, tests/runtime)
        assert page.inner_text("#decision-label") == d["label"]
        if real:
            assert d["predicted"] in pipeline.classes and 0.0 <= d["confidence"] <= 1.0
        else:
            assert d["label"] == "wave"
        # the gesture was at P3 (3 m, 0 deg): the estimated user position is there
        assert abs(d["user"]["range_m"] - 3.0) < 0.5 and abs(d["user"]["azimuth_deg"]) < 10, d["user"]
        page.close()
        assert not console.errors, console.errors
        assert not errors.records, errors.messages()


# ---------- the engineer's views: axes, colour bars, trail, range-Doppler, links ----------

PIXEL = """([id, x, y]) => {
    const c = document.getElementById(id), d = c.getContext('2d').getImageData(Math.round(x), Math.round(y), 1, 1).data;
    return [d[0], d[1], d[2]]; }"""


def test_axes_and_colour_bars_show_the_configured_ranges_and_the_range_doppler_map_real_data(browser, tmp_path):
    from types import SimpleNamespace

    from waveman.dashboard.live import FeatureView
    from waveman.dashboard.rangedoppler import RangeDopplerConfig
    from waveman.features.spectrogram import FeatureConfig

    fc = FeatureConfig(velocity_mps=(-2.0, 2.0), x_m=(-0.8, 0.8), z_m=(-0.5, 0.5))
    features = FeatureView.for_pipeline(SimpleNamespace(spec=SimpleNamespace(features=fc)))
    rd = RangeDopplerConfig(max_range_m=5.0, max_velocity_mps=3.0, range_bins=50, velocity_bins=30)
    src = ScriptedSource(events=[(0.8, 1.0)], distance_m=3.0)  # on boresight: the stand-in's torso is still
    with running(standin_dashboard(source=src, features=features, tmp_path=tmp_path, range_doppler=rd)) \
            as (base, dash, errors):
        page, console = open_page(browser, base)
        page.wait_for_function("window.waveman.stats.decisions > 0 && window.waveman.labels['spec-raw-0']",
                               timeout=6000)
        labels = page.evaluate("window.waveman.labels")
        # the range-Doppler view: Doppler -3..3 m/s across, range 0..5 m up, a log colour bar of counts
        ends = lambda ticks: (float(ticks[0]), float(ticks[-1]))  # noqa: E731
        assert ends(labels["rd"]["x"]) == (-3.0, 3.0) and ends(labels["rd"]["y"]) == (0.0, 5.0), labels["rd"]
        assert labels["rd"]["xTitle"] == "Doppler velocity (m/s)" and labels["rd"]["yTitle"] == "range (m)"
        assert labels["rd"]["barTitle"] == "points per cell" and labels["rd"]["bar"][:3] == ["0", "1", "3"]
        # the spectrograms: each channel's configured bin range, in its unit, over the segment's time in s
        for kind in ("raw", "aligned"):
            for c, (title, lo, hi) in enumerate([("Doppler (m/s)", -2.0, 2.0), ("x (m)", -0.8, 0.8),
                                                 ("z (m)", -0.5, 0.5)]):
                lab = labels[f"spec-{kind}-{c}"]
                assert (lab["yTitle"], *ends(lab["y"])) == (title, lo, hi), lab
                assert lab["xTitle"] == "time (s)" and lab["x"][0].strip("0.") == "" and lab["barTitle"] == "weight"
        d = page.evaluate("window.waveman.decision")
        duration_s = d["spec"]["raw"]["duration_s"]
        assert abs(duration_s - d["frames"] * 0.05) < 1e-6  # frames x the stand-in's 50 ms
        assert float(labels["spec-raw-0"]["x"][-1]) <= duration_s < float(labels["spec-raw-0"]["x"][-1]) + 0.5
        assert labels["spec-raw-0"]["bar"][0] == "0.00" and labels["spec-raw-0"]["bar"][-1] == "1.00"
        assert labels["topdown"]["xTitle"] == "x (m)" and labels["side"]["yTitle"] == "z (m)"
        assert labels["topdown"]["barTitle"] == "radial velocity (m/s)"
        # the map on the canvas: the torso's cell (3 m, 0 m/s) is the brightest colour, an empty cell
        # (1.5 m, -2.2 m/s, off the grid lines) the darkest
        box = page.evaluate("window.waveman.boxes.rd")

        def at(v_mps, r_m):
            return (box["x"] + (v_mps + 3.0) / 6.0 * box["w"], box["y"] + box["h"] - r_m / 5.0 * box["h"])

        torso = page.evaluate(PIXEL, ["rd", *at(0.1, 3.05)])
        empty = page.evaluate(PIXEL, ["rd", *at(-2.2, 1.5)])
        assert torso[0] > 200 and torso[1] > 200 and torso[2] < 120, torso  # viridis top: yellow
        assert empty == [68, 1, 84], empty  # viridis bottom: zero counts
        page.close()
        assert not console.errors, console.errors
        assert not errors.records, errors.messages()


class CircleSource(ScriptedSource):
    """One still point (v = 0, SNR 30 dB) moving on a circle of 2 m about (0, 3 m), 0.35 m a frame."""

    def frame(self, i):
        import numpy as np

        from waveman.radar.pointcloud import PointCloud

        a = 3.5 * i * self.frame_period_s
        return PointCloud.from_xyz([2.0 * np.sin(a)], [3.0 + 2.0 * np.cos(a)], [0.0], [0.0], [1.0], snr=[30.0],
                                   frame_index=i, timestamp=i * self.frame_period_s)


TRAIL_PIXELS = """() => {
    const W = window.waveman, c = document.getElementById('topdown'), b = W.boxes.topdown, L = W.layout;
    const xa = Math.max(L.max_range_m * Math.sin(L.fov_azimuth_deg * Math.PI / 180), 2.5);
    const X = (x) => b.x + (x + xa) / (2 * xa) * b.w, Y = (y) => b.y + b.h - y / L.max_range_m * b.h;
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    const alpha = (x, y) => d[(Math.round(y) * c.width + Math.round(x)) * 4 + 3];
    const out = {};
    for (const f of W.drawnTrail) out[W.drawn - f.i] = alpha(X(f.x[0]), Y(f.y[0]));
    return out; }"""


@pytest.mark.parametrize("trail_frames", [0, 8])
def test_point_views_draw_the_last_frames_fading(browser, tmp_path, trail_frames):
    with running(standin_dashboard(source=CircleSource(events=[]), tmp_path=tmp_path, trail_frames=trail_frames)) \
            as (base, dash, errors):
        page, console = open_page(browser, base)
        page.wait_for_function("window.waveman.stats.frameUpdates > 12", timeout=5000)
        assert page.inner_text("#trail-frames") == str(trail_frames)
        # the canvas's opacity (0-255) at the point of each frame the views hold, by age in frames
        alpha = {int(k): v for k, v in page.evaluate(TRAIL_PIXELS).items()}
        assert alpha[0] == 255, alpha  # the current frame's point, opaque
        if trail_frames == 0:
            assert set(alpha) == {0}, alpha  # no past frames kept
        else:
            # the last frames at opacity a = 0.6 (1 - age / 9) over the field of view's 0.07:
            # 255 (a + 0.07 (1 - a)) = 144 for the previous frame, 97 four frames back, 65 six back
            for age in (1, 2, 4, 6):
                a = 0.6 * (1 - age / 9)
                assert abs(alpha[age] - 255 * (a + 0.07 * (1 - a))) < 12, (age, alpha)
            assert sorted(alpha) == list(range(trail_frames + 1)), alpha
        page.close()
        assert not console.errors, console.errors
        assert not errors.records, errors.messages()


def test_link_badges_show_the_radar_and_robot_links_and_turn_down(browser, tmp_path):
    src = LinkedSource(events=[])
    robot_state = RobotStatePoll()
    with running(standin_dashboard(source=src, tmp_path=tmp_path, robot_state=robot_state)) as (base, dash, errors):
        page, console = open_page(browser, base)
        page.wait_for_function("document.getElementById('link-robot').textContent.startsWith('robot: up')",
                               timeout=4000)
        assert page.inner_text("#link-radar") == "radar: up (lost 0 frames)"
        assert page.get_attribute("#link-radar", "class") == "badge on"
        age_s = float(page.inner_text("#link-robot").removeprefix("robot: up (").removesuffix(" s)"))
        assert 0.0 <= age_s < 0.6
        src.link.up, src.link.lost_frames, src.link.reconnects = False, 7, 1
        src.link.error = "serial port closed"
        robot_state.ok = False
        page.wait_for_function("document.getElementById('link-radar').textContent.startsWith('radar: down')",
                               timeout=2000)
        assert page.inner_text("#link-radar") == "radar: down (lost 7 frames, 1 reconnect) \u00b7 serial port closed"
        assert page.get_attribute("#link-radar", "class") == "badge bad"
        page.wait_for_function("document.getElementById('link-robot').textContent.startsWith('robot: down')",
                               timeout=2000)
        assert page.inner_text("#link-robot").startswith("robot: down (last answer ")
        assert "connection refused" in page.get_attribute("#link-robot", "title")
        # the header (and the badges in it) stays in view when the page is scrolled
        page.set_viewport_size({"width": 1500, "height": 500})
        page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
        page.wait_for_timeout(100)
        assert page.evaluate("window.scrollY") > 300
        top = page.evaluate("document.getElementById('link-radar').getBoundingClientRect().top")
        assert 0 <= top < 40, top
        page.close()
        assert not console.errors, console.errors
        assert not errors.records, errors.messages()
