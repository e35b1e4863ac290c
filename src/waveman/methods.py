"""One registry of recognition methods: ours, its ablation rows and the reproduced baselines.

A :class:`Method` says everything a method is, beside its training schedule: how the input is
made (alignment method, input kind and channels: :meth:`Method.spec`), which classifier reads it
(model, attention), whether sparse spectrograms are enhanced first, and whether reject motions
are learnt as a class. It is the one place a method is defined::

    method("ours")                      # alignment + enhancer + GestureNet/DBCA (Sec. IV)
    method("alignment").attention       # "none": a Table III row, dataclasses.replace of ours
    list(METHODS)                       # every registered name

The Table III ablation rows are :func:`dataclasses.replace` of ``ours``; the Table IV methods are
entries of their own (:mod:`waveman.models.baselines`). :data:`ABLATION_ROWS` and
:data:`COMPARISON_ROWS` give the tables' row labels in the paper's order.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, Sequence

from .features.align import AlignConfig
from .features.spec import FeatureSpec
from .features.spectrogram import FeatureConfig

#: The range / Doppler / azimuth-time stack of ShuffleNet-Traj (and, with ET, 5D-DCN).
RANGE_DOPPLER_AZIMUTH = ("RT", "DT", "HT")
#: TS-DRSPA's spatial-position spectrums: x-, y- and z-time in the radar's Cartesian frame.
SPATIAL_POSITION = ("XT", "YT", "ZT")
#: The aligned channels of IWR1443 clouds: DT, XT, ZT of the simulated data and the depth YT.
IWR1443_CHANNELS = ("DT", "XT", "YT", "ZT")


@dataclass(frozen=True)
class Method:
    """A recognition method.

    Parameters
    ----------
    name : registry name (``ours``, ``baseline``, ``alignment``, ``ts-drspa``, ...).
    align_method : ``paper`` (Eq. (align_with_proj), Sec. IV-B), ``rigid`` or ``none`` (raw clouds).
    kind : ``spectrum`` (time-spectrograms, (C, H, T)) or ``range_angle`` (DI-Gesture's images).
    channels : spectrogram channels; empty = the feature preset's own (DT, XT, ZT).
    model : classifier name in :mod:`waveman.models.registry`.
    attention : GestureNet's channel attention (``dbca``, ``se`` or ``none``).
    enhance : train and apply the CycleGAN enhancer (Sec. IV-C) before the classifier.
    reject_class : learn reject motions (label ``none``) as one more class.
    spec_options : further :class:`FeatureSpec` fields, as ``(name, value)`` pairs (the Table IV
        inputs: DI-Gesture's gesture-centred window, TS-DRSPA's position alignment).
    """

    name: str
    align_method: Literal["paper", "rigid", "none"] = "paper"
    kind: Literal["spectrum", "range_angle"] = "spectrum"
    channels: tuple[str, ...] = ()
    model: str = "gesturenet"
    attention: str = "dbca"
    enhance: bool = True
    reject_class: bool = True
    spec_options: tuple[tuple[str, Any], ...] = ()

    @property
    def aligned(self) -> bool:
        """Whether the method reads aligned clouds (the ``ours`` family) rather than raw ones."""
        return self.align_method != "none"

    def spec(self, align_method: str | None = None, align: AlignConfig | None = None) -> FeatureSpec:
        """The FeatureSpec of this method; ``align_method`` overrides its own (a training override).

        The spectrogram windows follow the alignment: aligned instances sit at (0, y0, 0), raw ones
        anywhere in the room (unless a ``position_alignment`` option centres them too)."""
        al = align or AlignConfig()
        am = align_method or self.align_method
        opts = dict(self.spec_options)
        centred = am != "none" or opts.get("position_alignment", "none") != "none"
        fc = FeatureConfig.preset("aligned" if centred else "raw", reference_distance_m=al.reference_distance_m)
        if self.channels:
            fc = fc.replace(channels=tuple(self.channels))
        return FeatureSpec(kind=self.kind, align_method=am, features=fc, align=al, **opts)


METHODS: dict[str, Method] = {}


def register(m: Method) -> Method:
    """Add ``m`` to :data:`METHODS` (a name is registered once)."""
    if m.name in METHODS:
        raise ValueError(f"method {m.name!r} is registered already")
    METHODS[m.name] = m
    return m


def method(name: str) -> Method:
    """The registered method ``name``; ValueError listing the valid names otherwise."""
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"method: unknown {name!r}; choose one of {list(METHODS)}") from None


OURS = register(Method("ours"))
#: Ours-Basic / Table III's "Baseline (Raw Only)": no alignment, no enhancer, no attention.
BASELINE = register(replace(OURS, name="baseline", align_method="none", attention="none", enhance=False))
# Table III ablation rows.
register(replace(OURS, name="alignment", attention="none", enhance=False))
register(replace(OURS, name="alignment+enhancement", attention="none"))
register(replace(OURS, name="attention", align_method="none", enhance=False))
register(replace(OURS, name="alignment+attention", enhance=False))  # what the enhancer adds to Full Ours
# Table IV: the reproduced methods, each with its own input and classifier (docs/models.md).
# TS-DRSPA: the Cartesian spatial-position spectrums after its spatial position alignment.
register(Method("ts-drspa", align_method="none", channels=SPATIAL_POSITION, model="ts-drspa",
                attention="none", enhance=False, spec_options=(("position_alignment", "translate"),)))
# DI-Gesture: dynamic range-angle images in a window about the moving hand (its near-field image).
register(Method("di-gesture", align_method="none", kind="range_angle", model="di-gesture", attention="none",
                enhance=False, spec_options=(("ra_window", "gesture"),)))
register(Method("shufflenet-traj", align_method="none", channels=RANGE_DOPPLER_AZIMUTH, model="shufflenet-traj",
                attention="none", enhance=False))
register(Method("5d-dcn", align_method="none", channels=(*RANGE_DOPPLER_AZIMUTH, "ET"), model="5d-dcn",
                attention="none", enhance=False))

#: Table III rows in the paper's order: (row label, method).
ABLATION_ROWS: tuple[tuple[str, str], ...] = (
    ("Baseline (Raw Only)", "baseline"), ("w/ Alignment", "alignment"),
    ("w/ Alignment+Enh.", "alignment+enhancement"), ("w/ Attention Only", "attention"),
    ("w/ Alignment+Attn", "alignment+attention"), ("Full Ours (A+E+Attn)", "ours"))
#: Table IV rows: (row label, method).
COMPARISON_ROWS: tuple[tuple[str, str], ...] = (
    ("TS-DRSPA", "ts-drspa"), ("DI-Gesture", "di-gesture"), ("ShuffleNet-Traj", "shufflenet-traj"),
    ("5D-DCN", "5d-dcn"), ("Ours-Basic", "baseline"), ("Ours", "ours"))


def mhomeges_spec(name: str, aligned_channels: Sequence[str] = IWR1443_CHANNELS,
                  align_method: str | None = None) -> FeatureSpec:
    """The FeatureSpec of method ``name`` for IWR1443 clouds of people 1.2-3 m away (mHomeGes and
    its simulated twin), with the shapes of the simulated-data spec, so the same models apply.

    - Aligned methods: the spectrogram channels ``aligned_channels``; raw methods keep their own.
    - Doppler window +-5.7 m/s: the demo quantises Doppler in 0.356 m/s steps up to about +-5 m/s,
      so 32 bins of 0.356 m/s hold one quantisation level each (+-2.5 m/s would cut arm swings
      and leave every other bin empty).
    - x/z windows +-0.8 m about the centre: arm gestures at these distances span about +-0.6 m
      and the far-range angular noise widens them.
    - An SNR-time channel (``ST``) is referenced to its session (participant and distance;
      ``FeatureConfig.snr_reference``): its level differs by several dB between participants at
      one distance.
    - DBSCAN eps 0.3 m, 4 samples: at 2.55-3 m the arm gives about 14 points per frame after
      cleaning, half of the near-range density, and 0.15 m splits it into fragments.
    """
    base = method(name).spec(align_method)
    al = replace(base.align, dbscan_eps_m=0.3, dbscan_min_samples=4, reference_distance_m=1.5)
    f = base.features
    if base.align_method != "none":
        f = replace(f, channels=tuple(aligned_channels), velocity_mps=(-5.7, 5.7), x_m=(-0.8, 0.8), z_m=(-0.8, 0.8),
                    snr_reference="session" if "ST" in aligned_channels else "none",
                    range_m=(al.reference_distance_m - 0.8, al.reference_distance_m + 0.8),
                    y_m=(al.reference_distance_m - 0.8, al.reference_distance_m + 0.8))
    else:
        f = replace(f, velocity_mps=(-5.7, 5.7))
    return replace(base, align=al, features=f)


def radar_spec(name: str, radar: str | None, align_method: str | None = None,
               channels: Sequence[str] | None = None) -> FeatureSpec:
    """The FeatureSpec of method ``name`` for clouds of the radar preset ``radar``: the IWR1443's
    (:func:`mhomeges_spec`, its aligned channels ``channels``, default :data:`IWR1443_CHANNELS`) or
    the method's own (:meth:`Method.spec`, the paper's radar) for any other, with ``channels`` if given."""
    if radar == "iwr1443":
        return mhomeges_spec(name, channels or IWR1443_CHANNELS, align_method=align_method)
    spec = method(name).spec(align_method)
    if channels:
        spec = replace(spec, features=replace(spec.features, channels=tuple(channels),
                                              snr_reference="session" if "ST" in channels else "none"))
    return spec
