"""Checks of a TI mmWave SDK demo ``.cfg`` made before any line is sent to the board.

A board answers a bad line with a bare ``Error -1``, often after the earlier lines changed its
state. So the whole file is checked first, line by line, with messages that name the line:

* every command must be one the SDK's out-of-box demo knows (:data:`DEMO_COMMANDS`), and not
  one WaveMan cannot read the output of (:data:`UNSUPPORTED`: advanced frames, continuous
  wave), with the number of arguments the demo's CLI expects (:data:`ARITY`);
* values must lie in the ranges the SDK documents: ``frameCfg`` chirp indices 0..511,
  ``numLoops`` 1..255, ``numFrames`` 0..65535 (0 = infinite), trigger 1 (software) or 2
  (hardware); ``chirpCfg`` indices 0..511; ``profileCfg`` start frequency in the band of the
  board (60-64 GHz for the IWR6843/6443, 76-81 GHz for the IWR1443/1642/1843) and the whole
  ramp (``startFreq + freqSlopeConst x rampEndTime``) inside that band; the frame period at
  most 1.342 s (the 28-bit frame-period register counts 5 ns);
* and the physics must fit: the ADC samples (``adcStartTime + numAdcSamples /
  digOutSampleRate``) inside the ramp, the chirps of one frame
  (``numLoops x chirps x (idleTime + rampEndTime)``) inside the frame period.
"""

from __future__ import annotations

import math
import re
from typing import Sequence

#: Commands of the SDK 1.x-3.x out-of-box demo CLI (the IWR1443, xWR16xx, xWR18xx, xWR68xx demos).
DEMO_COMMANDS = frozenset((
    "sensorStart", "sensorStop", "flushCfg", "dfeDataOutputMode", "channelCfg", "adcCfg", "adcbufCfg",
    "profileCfg", "chirpCfg", "frameCfg", "lowPower", "guiMonitor", "cfarCfg", "cfarFovCfg", "aoaFovCfg",
    "peakGrouping", "multiObjBeamForming", "calibDcRangeSig", "clutterRemoval", "extendedMaxVelocity",
    "compRangeBiasAndRxChanPhase", "measureRangeBiasAndRxChanPhase", "CQRxSatMonitor", "CQSigImgMonitor",
    "analogMonitor", "lvdsStreamCfg", "bpmCfg", "nearFieldCfg", "calibData", "configDataPort",
    "queryDemoStatus", "version", "help",
))
#: Demo commands whose output WaveMan cannot read, and why.
UNSUPPORTED = {
    "advFrameCfg": "advanced frames (sub-frames) are not supported; use frameCfg with dfeDataOutputMode 1",
    "subFrameCfg": "advanced frames (sub-frames) are not supported; use frameCfg with dfeDataOutputMode 1",
    "contModeCfg": "continuous-wave mode sends no frames; use frameCfg with dfeDataOutputMode 1",
}
#: Argument counts the demo's CLI accepts (it answers anything else with an error).
ARITY = {"profileCfg": 14, "chirpCfg": 8, "frameCfg": 7, "dfeDataOutputMode": 1}

_PROFILE = ("profileId", "startFreq", "idleTime", "adcStartTime", "rampEndTime", "txOutPower", "txPhaseShifter",
            "freqSlopeConst", "txStartTime", "numAdcSamples", "digOutSampleRate", "hpfCornerFreq1",
            "hpfCornerFreq2", "rxGain")
_CHIRP = ("startIdx", "endIdx", "profileId", "startFreqVar", "freqSlopeVar", "idleTimeVar", "adcStartTimeVar",
          "txEnable")
_FRAME = ("chirpStartIdx", "chirpEndIdx", "numLoops", "numFrames", "framePeriodicity", "triggerSelect",
          "frameTriggerDelay")

#: RF bands (GHz) of the boards, from their data sheets.
BANDS_GHZ = {"iwr6843": (60.0, 64.0), "iwr6443": (60.0, 64.0), "iwr1443": (76.0, 81.0),
             "iwr1642": (76.0, 81.0), "iwr1843": (76.0, 81.0)}
MAX_CHIRP_INDEX = 511
MAX_LOOPS = 255
MAX_FRAMES = 65535
#: 2^28 x 5 ns: the longest frame period the front end can count.
MAX_FRAME_PERIOD_MS = (1 << 28) * 5e-6


class CfgError(ValueError):
    """A .cfg line the board would refuse (or WaveMan could not read); the message names the line."""


def numbered_lines(text: str) -> list[tuple[int, str]]:
    """``(line number, command line)`` of a .cfg: comments (``%``) and blank lines removed."""
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("%", 1)[0].strip()
        if line:
            out.append((number, line))
    return out


def _numbers(where: str, command: str, words: Sequence[str], names: Sequence[str]) -> dict[str, float]:
    values = {}
    for name, word in zip(names, words):
        try:
            v = float(word)
        except ValueError:
            raise CfgError(f"{where}: {command} {name} {word!r} is not a number") from None
        if not math.isfinite(v):
            raise CfgError(f"{where}: {command} {name} {word!r} is not a finite number")
        values[name] = v
    return values


def _in_range(where: str, command: str, name: str, v: float, lo: float, hi: float, unit: str = "") -> None:
    if not lo <= v <= hi:
        raise CfgError(f"{where}: {command} {name} {v:g}{unit} is outside the SDK's range {lo:g}..{hi:g}{unit}")


def _integer(where: str, command: str, name: str, v: float) -> int:
    if not float(v).is_integer():
        raise CfgError(f"{where}: {command} {name} {v:g} must be an integer")
    return int(v)


def check_cfg(text: str, source: str = "cfg", board: str | None = None) -> list[tuple[int, str]]:
    """The numbered command lines of a .cfg, once every line passed the checks of this module.

    Parameters
    ----------
    text : the .cfg file's text.
    source : the name used in messages (the file's path).
    board : ``iwr6843``, ``iwr1443``, ... (:data:`BANDS_GHZ`) to check the start frequency
        against that board's band; None accepts either band.

    Raises
    ------
    CfgError naming the file, the line number, the command and the value.
    """
    if board is not None and board not in BANDS_GHZ:
        raise CfgError(f"board {board!r}: expected one of {', '.join(sorted(BANDS_GHZ))}")
    lines = numbered_lines(text)
    profiles: dict[int, tuple[float, str]] = {}   # profileId -> (chirp time us, where)
    for number, line in lines:
        where = f"{source} line {number}"
        command, *args = re.split(r"\s+", line)
        if command in UNSUPPORTED:
            raise CfgError(f"{where}: {command} is not supported: {UNSUPPORTED[command]}")
        if command not in DEMO_COMMANDS:
            raise CfgError(f"{where}: unknown command {command!r} (not a command of the mmWave SDK demo)")
        if command in ARITY and len(args) != ARITY[command]:
            raise CfgError(f"{where}: {command} takes {ARITY[command]} values, got {len(args)}")
        if command == "dfeDataOutputMode":
            mode = _numbers(where, command, args, ("modeType",))["modeType"]
            if mode != 1:
                raise CfgError(f"{where}: dfeDataOutputMode {mode:g} is not supported: WaveMan reads frames "
                               "(mode 1, frameCfg); 2 is continuous wave and 3 advanced frames")
        elif command == "profileCfg":
            p = _numbers(where, command, args, _PROFILE)
            _check_profile(where, p, board)
            profiles[int(p["profileId"])] = (p["idleTime"] + p["rampEndTime"], where)
        elif command == "chirpCfg":
            c = _numbers(where, command, args, _CHIRP)
            start = _integer(where, command, "startIdx", c["startIdx"])
            end = _integer(where, command, "endIdx", c["endIdx"])
            _in_range(where, command, "startIdx", start, 0, MAX_CHIRP_INDEX)
            _in_range(where, command, "endIdx", end, start, MAX_CHIRP_INDEX)
        elif command == "frameCfg":
            _check_frame(where, _numbers(where, command, args, _FRAME), profiles)
    return lines


def _check_profile(where: str, p: dict[str, float], board: str | None) -> None:
    cmd = "profileCfg"
    f0 = p["startFreq"]
    bands = [BANDS_GHZ[board]] if board else sorted(set(BANDS_GHZ.values()))
    band = next((b for b in bands if b[0] <= f0 <= b[1]), None)
    if band is None:
        names = board.upper() if board else "any TI mmWave board"
        raise CfgError(f"{where}: {cmd} startFreq {f0:g} GHz is outside the band of {names} "
                       f"({', '.join(f'{lo:g}-{hi:g} GHz' for lo, hi in bands)})")
    for name in ("idleTime", "adcStartTime", "txStartTime"):
        if p[name] < 0:
            raise CfgError(f"{where}: {cmd} {name} {p[name]:g} us must not be negative")
    for name in ("rampEndTime", "numAdcSamples", "digOutSampleRate"):
        if p[name] <= 0:
            raise CfgError(f"{where}: {cmd} {name} {p[name]:g} must be positive")
    _integer(where, cmd, "numAdcSamples", p["numAdcSamples"])
    f_end = f0 + p["freqSlopeConst"] * p["rampEndTime"] * 1e-3   # MHz/us x us = MHz
    if not band[0] <= f_end <= band[1] + 1e-9:
        raise CfgError(f"{where}: {cmd} the ramp ends at {f_end:.3f} GHz (startFreq {f0:g} GHz + freqSlopeConst "
                       f"{p['freqSlopeConst']:g} MHz/us x rampEndTime {p['rampEndTime']:g} us), outside the "
                       f"{band[0]:g}-{band[1]:g} GHz band")
    sampling_end_us = p["adcStartTime"] + p["numAdcSamples"] / p["digOutSampleRate"] * 1e3   # ksps
    if sampling_end_us > p["rampEndTime"] + 1e-9:
        raise CfgError(f"{where}: {cmd} the ADC samples until {sampling_end_us:.2f} us (adcStartTime "
                       f"{p['adcStartTime']:g} + numAdcSamples {p['numAdcSamples']:g} / digOutSampleRate "
                       f"{p['digOutSampleRate']:g} ksps), after rampEndTime {p['rampEndTime']:g} us")


def _check_frame(where: str, f: dict[str, float], profiles: dict[int, tuple[float, str]]) -> None:
    cmd = "frameCfg"
    start = _integer(where, cmd, "chirpStartIdx", f["chirpStartIdx"])
    end = _integer(where, cmd, "chirpEndIdx", f["chirpEndIdx"])
    _in_range(where, cmd, "chirpStartIdx", start, 0, MAX_CHIRP_INDEX)
    _in_range(where, cmd, "chirpEndIdx", end, start, MAX_CHIRP_INDEX)
    loops = _integer(where, cmd, "numLoops", f["numLoops"])
    _in_range(where, cmd, "numLoops", loops, 1, MAX_LOOPS)
    _in_range(where, cmd, "numFrames", _integer(where, cmd, "numFrames", f["numFrames"]), 0, MAX_FRAMES)
    period_ms = f["framePeriodicity"]
    if not 0 < period_ms <= MAX_FRAME_PERIOD_MS:
        raise CfgError(f"{where}: {cmd} framePeriodicity {period_ms:g} ms is outside the SDK's range "
                       f"(0, {MAX_FRAME_PERIOD_MS:.3f}] ms")
    if f["triggerSelect"] not in (1, 2):
        raise CfgError(f"{where}: {cmd} triggerSelect {f['triggerSelect']:g} must be 1 (software) or 2 (hardware)")
    if f["frameTriggerDelay"] < 0:
        raise CfgError(f"{where}: {cmd} frameTriggerDelay {f['frameTriggerDelay']:g} ms must not be negative")
    if profiles:
        chirp_us = max(t for t, _ in profiles.values())
        active_ms = loops * (end - start + 1) * chirp_us * 1e-3
        if active_ms > period_ms:
            raise CfgError(f"{where}: {cmd} the chirps of one frame last {active_ms:.3f} ms ({loops} loops x "
                           f"{end - start + 1} chirps x {chirp_us:g} us), longer than framePeriodicity "
                           f"{period_ms:g} ms")
