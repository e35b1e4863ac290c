"""The .cfg checks made before anything is sent to a TI board: commands, counts, the SDK's ranges."""

from __future__ import annotations

import pytest

from waveman.io.ti_cfg import MAX_FRAME_PERIOD_MS, CfgError, check_cfg, numbered_lines

GOOD = """% IWR6843
sensorStop
flushCfg
dfeDataOutputMode 1
profileCfg 0 60 7 6 57 0 0 70 1 256 5500 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
frameCfg 0 1 16 0 50 1 0
sensorStart
"""


def with_line(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


def test_a_good_cfg_passes_with_its_line_numbers():
    lines = check_cfg(GOOD, "r.cfg", board="iwr6843")
    assert lines[0] == (2, "sensorStop") and lines[-1] == (9, "sensorStart") and len(lines) == 8
    assert numbered_lines("a\n\n  % c\nb % tail\n") == [(1, "a"), (4, "b")]


@pytest.mark.parametrize("old, new, message", [
    ("frameCfg 0 1 16 0 50 1 0", "advFrameCfg 1 0 0 1 0", "r.cfg line 8: advFrameCfg is not supported"),
    ("flushCfg", "subFrameCfg 0 0 0 1 16 50 0 1 1 50", "r.cfg line 3: subFrameCfg is not supported"),
    ("flushCfg", "profileCgf 0 60", "r.cfg line 3: unknown command 'profileCgf'"),
    ("dfeDataOutputMode 1", "dfeDataOutputMode 3", "r.cfg line 4: dfeDataOutputMode 3 is not supported"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 16 0 50", "r.cfg line 8: frameCfg takes 7 values, got 5"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 256 0 50 1 0", "numLoops 256 is outside the SDK's range 1..255"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 0 0 50 1 0", "numLoops 0 is outside the SDK's range 1..255"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 512 16 0 50 1 0", "chirpEndIdx 512 is outside the SDK's range 0..511"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 1 0 16 0 50 1 0", "chirpEndIdx 0 is outside the SDK's range 1..511"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 16 70000 50 1 0", "numFrames 70000 is outside"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 16 0 1400 1 0", "framePeriodicity 1400 ms is outside"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 16 0 0 1 0", "framePeriodicity 0 ms is outside"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 16 0 50 3 0", "triggerSelect 3 must be 1"),
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 16 0 abc 1 0", "framePeriodicity 'abc' is not a number"),
    # 255 loops x 2 chirps x 64 us = 32.64 ms of chirps cannot repeat every 30 ms
    ("frameCfg 0 1 16 0 50 1 0", "frameCfg 0 1 255 0 30 1 0", "last 32.640 ms"),
    ("chirpCfg 1 1 0 0 0 0 0 4", "chirpCfg 1 600 0 0 0 0 0 4", "endIdx 600 is outside the SDK's range 1..511"),
    ("profileCfg 0 60 7 6 57", "profileCfg 0 59 7 6 57", "startFreq 59 GHz is outside the band of IWR6843 (60-64 GHz)"),
    ("profileCfg 0 60 7 6 57", "profileCfg 0 77 7 6 57", "startFreq 77 GHz is outside the band of IWR6843"),
    # 62 GHz + 70 MHz/us x 57 us = 65.99 GHz
    ("profileCfg 0 60 7 6 57", "profileCfg 0 62 7 6 57", "the ramp ends at 65.990 GHz"),
    # 6 us + 512 samples / 5500 ksps = 99.1 us > 57 us of ramp
    ("1 256 5500", "1 512 5500", "the ADC samples until 99.09 us"),
    ("1 256 5500", "1 256.5 5500", "numAdcSamples 256.5 must be an integer"),
])
def test_bad_lines_are_named_with_their_number(old, new, message):
    with pytest.raises(CfgError) as info:
        check_cfg(with_line(old, new), "r.cfg", board="iwr6843")
    assert message in str(info.value), str(info.value)
    assert str(info.value).startswith("r.cfg line ")


def test_without_a_board_either_band_is_accepted_but_not_between_them():
    check_cfg(with_line("profileCfg 0 60 7 6 57 0 0 70", "profileCfg 0 77 7 6 57 0 0 70"))
    with pytest.raises(CfgError, match="startFreq 70 GHz is outside the band of any TI mmWave board"):
        check_cfg(with_line("profileCfg 0 60 7 6 57 0 0 70", "profileCfg 0 70 7 6 57 0 0 70"))


def test_the_longest_frame_period_is_the_28_bit_register_of_5_ns():
    assert MAX_FRAME_PERIOD_MS == pytest.approx(1342.177, abs=1e-3)
    check_cfg(with_line("0 50 1 0", "0 1342 1 0"))


def test_unknown_board_is_named():
    with pytest.raises(CfgError, match="board 'iwr9999'"):
        check_cfg(GOOD, board="iwr9999")
