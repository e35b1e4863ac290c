"""Online session adaptation (``waveman serve --adapt online``): each person at each place is
answered with the statistics of what that session has shown so far.

A model trained with ``train.adapt="online"`` (``waveman train --recipe real``) reads its inputs
referenced to their session (:mod:`waveman.features.session`): the SNR channel against the
session's SNR level, every channel less the session's mean input, and its BatchNorm layers
normalise with the session's statistics (AdaBN; Li et al., ICLR-W 2017). Offline those statistics
come from the whole session; here they are kept causally:

- **Sessions by place.** The alignment's user position (the tracker) names the session: a segment
  whose user stands within :attr:`AdaptConfig.radius_m` of a session's running position belongs to
  it, otherwise it opens a new one. At most :attr:`AdaptConfig.max_sessions` are kept; the one
  unused longest is forgotten.
- **Input statistics on the decision path.** A session remembers its last
  :attr:`AdaptConfig.capacity` inputs; a decision references its input with the statistics of
  those and of itself (a decision uses only frames already seen), shrunk towards the training
  statistics by :attr:`AdaptConfig.prior_rows` pseudo-inputs
  (:class:`~waveman.features.session.RunningSession`). That is a few array sums.
- **AdaBN off the decision path.** After a decision, a worker thread re-estimates the session's
  BatchNorm statistics on its remembered inputs (one batched forward pass), blended with the
  training statistics the same way, compiles the copy for the pipeline's engine
  (:meth:`~waveman.pipeline.Pipeline.compile`: onnxruntime) and swaps it in. Until then the session
  answers with the previous copy (or the trained model). ``synchronous=True`` runs the update
  right after the decision instead: what happens when it finishes before the next segment comes,
  which a segment rate of about one a second leaves ample time for; the evaluation uses it, so its
  figures do not depend on thread timing.
- **Self-training off the decision path.** Every :attr:`AdaptConfig.self_train_every` usable
  segments the worker fine-tunes a copy of the trained model on the sessions' confident answers and
  the bundle's labelled anchors (:meth:`OnlineAdapter._self_train`); every session's AdaBN copy is
  then made from it. The offline recipe's pooled self-training (:mod:`waveman.train.adapt`, step 3)
  on what the robot has seen so far, without its class balancing.
- **What enters a session.** Every segment the model can read (usable and not over-long; the
  recogniser drops over-long ones before the model) enters its session's statistics, whatever the
  answer, as every row of a session enters them offline. An answer cannot gate it: a session far
  from the training statistics is answered with the reject class until it has adapted.

Memory is bounded: ``max_sessions * capacity`` inputs, ``self_train_pool`` more for self-training,
``max_sessions`` model copies and one self-trained one.
"""

from __future__ import annotations

import math
import queue
import threading
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..configio import ConfigError
from ..features.session import RunningSession
from ..labels import NONE
from ..train.adapt import SELF_TRAIN_LR_SCALE, self_train_pooled, session_batchnorm

#: The runtime's self-training (:attr:`AdaptConfig.self_train_every`): the share of each answered
#: class kept as pseudo-labels (the most confident) and the fine-tuning epochs of each of its two
#: rounds, the offline recipe's (``--self-train-keep 0.8 --self-train-epochs 8``).
SELF_TRAIN_KEEP = 0.8
SELF_TRAIN_EPOCHS = 8
_SELF_TRAIN = object()  # the worker's self-training job


@dataclass(frozen=True)
class AdaptConfig:
    """How sessions are told apart and how much of them is remembered (module docstring)."""

    radius_m: float = 0.75
    max_sessions: int = 8
    capacity: int = 64
    prior_rows: float = 10.0
    adabn: bool = True
    #: Count each remembered input as its class template plus the session's offset
    #: (:class:`~waveman.features.session.RunningSession`); the classes are re-answered after each
    #: decision, off the decision path. Needs a bundle with class templates.
    class_templates: bool = True
    #: AdaBN starts once a session has remembered this many inputs.
    adabn_min_rows: int = 4
    #: Self-training: every this many usable segments (0: never), a copy of the model is fine-tuned
    #: off the decision path on the confident answers of the last :attr:`self_train_pool` segments
    #: of every session, with the bundle's labelled anchors. Needs a bundle with anchors.
    self_train_every: int = 64
    self_train_pool: int = 512

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ConfigError(f"adapt.radius_m: must be > 0, got {self.radius_m}")
        for k in ("max_sessions", "capacity", "adabn_min_rows", "self_train_pool"):
            if not isinstance(getattr(self, k), int) or getattr(self, k) < 1:
                raise ConfigError(f"adapt.{k}: must be an integer >= 1, got {getattr(self, k)!r}")
        if not isinstance(self.self_train_every, int) or self.self_train_every < 0:
            raise ConfigError(f"adapt.self_train_every: must be an integer >= 0, got {self.self_train_every!r}")
        if not (math.isfinite(self.prior_rows) and self.prior_rows > 0):
            raise ConfigError(f"adapt.prior_rows: must be > 0, got {self.prior_rows}")


@dataclass
class Session:
    """One person at one place: running position, input statistics, AdaBN model copy."""

    index: int
    position: np.ndarray        # (x, y) metres, the running mean of its users' positions
    stats: RunningSession
    model: Any = None           # its AdaBN copy (torch, or compiled for onnxruntime), None: the trained model
    decisions: int = 0


class OnlineAdapter:
    """Answers segments like :meth:`waveman.pipeline.Pipeline.predict`, each with its session's statistics."""

    def __init__(self, pipeline, config: AdaptConfig | None = None, synchronous: bool = False):
        if not getattr(pipeline, "adaptive", False):
            raise ValueError("--adapt online: the bundle's model reads absolute inputs (trained without session "
                             "statistics); train one with `waveman train --recipe real`, or serve without --adapt")
        self.pipeline, self.config, self.synchronous = pipeline, config or AdaptConfig(), synchronous
        self.sessions: OrderedDict[int, Session] = OrderedDict()
        #: What every session's AdaBN copy starts from: the trained model, then the self-trained copy.
        self.base = pipeline.model
        prior = pipeline.session_prior
        self._anchors = None if prior.get("anchor_inputs") is None else (
            np.asarray(prior["anchor_inputs"], np.float32), np.asarray(prior["anchor_labels"], np.int64))
        #: (session index, raw input) of the last usable segments, for self-training
        self.memory: deque = deque(maxlen=self.config.self_train_pool)
        self.self_trained = 0  # self-training rounds done
        self._usable = 0
        self._next = 0
        self._lock = threading.Lock()
        self._queue: queue.Queue | None = None
        self._worker: threading.Thread | None = None

    # -- sessions ---------------------------------------------------------------------------------
    def session_for(self, user) -> Session:
        """The session of a segment whose user stands at ``user`` (UserPosition or None: the last one)."""
        pos = None if user is None else np.array([float(user.x), float(user.y)])
        with self._lock:
            best = None
            if pos is not None and self.sessions:
                d = {k: float(np.linalg.norm(s.position - pos)) for k, s in self.sessions.items()}
                k = min(d, key=d.get)
                best = self.sessions[k] if d[k] <= self.config.radius_m else None
            elif pos is None and self.sessions:
                best = next(reversed(self.sessions.values()))
            if best is None:
                stats = self.pipeline.new_session(self.config.prior_rows, self.config.capacity)
                if not self.config.class_templates:
                    stats.class_means = None
                best = Session(self._next, pos if pos is not None else np.zeros(2), stats)
                self._next += 1
                self.sessions[best.index] = best
                while len(self.sessions) > self.config.max_sessions:
                    self.sessions.popitem(last=False)
            self.sessions.move_to_end(best.index)
            return best

    # -- answering --------------------------------------------------------------------------------
    def predict(self, frames):
        """The Prediction of one segment with its session's statistics; a usable segment then enters
        its session (module docstring)."""
        from ..pipeline import Prediction  # the pipeline imports nothing of the runtime

        p = self.pipeline
        f = p.featurize(frames)
        if not f.usable:
            return Prediction(NONE, 0.0, {}, f.user, False, f.reason)
        s = self.session_for(f.user)
        with self._lock:
            x = s.stats.prepare(f.x, include=True)[None]
            model = s.model
        prob = p.probabilities(x, model=model, calibrate=False)[0]
        if p.calibration is not None and self._personal(s):
            prob = p.recalibrate(prob[None])[0]
        answer = p.answer(prob, f)
        if answer.usable:
            with self._lock:
                s.stats.add(f.x, int(np.argmax(prob)))  # counted as the class it was answered as
                s.decisions += 1
                if f.user is not None:  # the running mean of the session's places
                    here = np.array([float(f.user.x), float(f.user.y)])
                    s.position = s.position + (here - s.position) / s.decisions
                if self.self_training:
                    self.memory.append((s.index, f.x))
                self._usable += 1
            self._schedule(s)
            if self.self_training and self._usable % self.config.self_train_every == 0:
                self._submit(_SELF_TRAIN)
        return answer

    @property
    def self_training(self) -> bool:
        """Whether the adapter self-trains: :attr:`AdaptConfig.self_train_every` > 0 and a bundle with anchors."""
        return self.config.self_train_every > 0 and self._anchors is not None

    def _personal(self, s: Session) -> bool:
        """Whether session ``s`` is the enrolled person's, for a personal bundle: its mean input is
        nearer the one of the person's enrolment session than the training set's, once it has
        shown :attr:`AdaptConfig.adabn_min_rows` inputs. A bundle enrolled without a session mean
        applies its recalibration everywhere."""
        mine = self.pipeline.calibration.get("session_mean")
        if mine is None:
            return True
        with self._lock:
            if len(s.stats) < self.config.adabn_min_rows:
                return False
            m = s.stats.current_mean()
        prior = self.pipeline.session_prior["mean_input"]
        return float(np.linalg.norm(m - mine)) < float(np.linalg.norm(m - prior))

    def _schedule(self, s: Session) -> None:
        if not (self.config.adabn or s.stats.class_means is not None) or len(s.stats) < self.config.adabn_min_rows:
            return
        self._submit(s)

    def _submit(self, job) -> None:
        """Run ``job`` (a session to update, or self-training) now when synchronous, else on the worker."""
        if self.synchronous:
            self._do(job)
            return
        if self._worker is None:
            self._queue = queue.Queue()
            self._worker = threading.Thread(target=self._run, name="waveman-adapt", daemon=True)
            self._worker.start()
        self._queue.put(job)

    def _do(self, job) -> None:
        if job is _SELF_TRAIN:
            self._self_train()
        else:
            self._update(job)

    def _self_train(self) -> None:
        """Fine-tune a copy of the trained model on the remembered segments of every live session, each
        prepared with its session's statistics and answered with AdaBN on the session, the most confident
        :data:`SELF_TRAIN_KEEP` of each answered class kept, together with the anchors; two rounds, the
        first labelled by the trained model, the second by the first's copy
        (:func:`~waveman.train.adapt.self_train_pooled`, not class-balanced: a stream need not show the
        gestures evenly). Each self-training starts afresh from the trained model, so no error of an
        earlier one is fine-tuned on. Every session's AdaBN copy is then made from it."""
        with self._lock:
            groups: dict[int, list[np.ndarray]] = {}
            for i, x in self.memory:
                if i in self.sessions:
                    groups.setdefault(i, []).append(x)
            xs = [self.sessions[i].stats.prepare(np.stack(v)) for i, v in groups.items()]
            live = list(self.sessions.values())
        if not xs:
            return
        train = self.pipeline.metadata.get("train", {}) if isinstance(self.pipeline.metadata, dict) else {}
        ax, ay = self._anchors
        self.base = self_train_pooled(self.pipeline.model, xs, ax, ay,
                                      lr=float(train.get("lr", 1e-3)) * SELF_TRAIN_LR_SCALE,
                                      batch_size=int(train.get("batch_size", 64)),
                                      label_smoothing=float(train.get("label_smoothing", 0.0)),
                                      epochs=SELF_TRAIN_EPOCHS, keep=SELF_TRAIN_KEEP, seed=self.self_trained,
                                      balance=False)
        self.self_trained += 1
        for s in live:
            if len(s.stats) >= self.config.adabn_min_rows:
                self._update(s)

    def _update(self, s: Session) -> None:
        """AdaBN on the session's remembered inputs; with class templates, the inputs answered again
        with the new statistics (one batched pass) so each counts as the class it now looks like."""
        with self._lock:
            x, seen = s.stats.prepared_inputs(), s.decisions
        trained = self.base is self.pipeline.model
        m = session_batchnorm(self.base, x, self.config.prior_rows) if self.config.adabn else \
            None if trained else self.base
        labels = None
        if s.stats.class_means is not None:
            labels = self.pipeline.probabilities(x, model=m, calibrate=False).argmax(axis=1).tolist()
        if m is not None and not self.synchronous:  # serve: the session's copy on the pipeline's engine
            m = self.pipeline.compile(m)
        with self._lock:
            s.model = m
            if labels is not None and s.decisions == seen:  # nothing added meanwhile (threaded mode)
                s.stats.relabel(labels)

    def _run(self) -> None:
        while True:
            s = self._queue.get()
            try:
                if s is None:
                    return
                self._do(s)
            finally:
                self._queue.task_done()

    def wait(self) -> None:
        """Block until the queued updates and self-training are done (tests, orderly shutdown)."""
        if self._queue is not None:
            self._queue.join()

    def close(self) -> None:
        """Stop the worker thread after the queued updates."""
        if self._worker is not None:
            self._queue.put(None)
            self._worker.join(timeout=5)
            self._worker = None
