"""Enrolment of a new person (``waveman enroll``): a few labelled repetitions of every gesture
recalibrate a bundle's answers for that person.

The model is left as it is. Its answers p (K,) on the person's repetitions fit a multinomial
logistic recalibration of the log-probabilities (Platt scaling / matrix scaling; Guo et al.,
ICML 2017, Sec. 4.2), shrunk towards the identity::

    p' = softmax(W log p + b)
    W, b = argmin  mean_i CE(softmax(W log p_i + b), y_i) + l2 * (||W - I||_F^2 + ||b||^2)

fitted by L-BFGS from W = I, b = 0, the identity: without evidence the answers do not change.
Only the rows of the classes the person performed are fitted; the others (the reject class
``"none"``) keep their identity row. The personal bundle serves p' like any other bundle
(:meth:`waveman.pipeline.Pipeline.recalibrate`).
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Sequence

import numpy as np
from scipy.optimize import minimize

from ..labels import NONE
from ..pipeline import Pipeline
from .adapt import session_batchnorm

#: Repetitions of every gesture of the bundle an enrolment needs at least.
ENROLL_MIN_REPS = 3

#: Strength of the shrinkage towards the identity, against the *mean* cross-entropy. With the
#: 3 repetitions of 10 gestures of a typical enrolment (30 rows) it is a Gaussian prior of standard
#: deviation 1 / sqrt(2 * 30 * l2) = 0.13 on every entry of W - I and b: a bias of a few nats (one
#: gesture answered as another for this person) is still learnt, while the 110 free entries cannot
#: memorise 30 rows. Measured streamed with ``--adapt online`` on the mHomeGes participants never
#: trained on, 2.55-3 m (docs/results.md): each enrolled with 3 repetitions per gesture scores
#: 64.4 / 68.4 / 67.9 % at l2 = 0.03 / 0.3 / 1.0 (64.7 % not enrolled), and a personal bundle of one
#: of them scores the three others 58.9 / 67.5 / 68.1 % (69.4 % for the base bundle): a loose fit
#: learns the 30 rows (100 % right on them at 0.03) and costs everyone else. More repetitions weigh
#: more against the same prior.
ENROLL_L2 = 1.0

#: Log-probabilities are taken of the answers clipped here (as :meth:`Pipeline.recalibrate` does).
PROB_FLOOR = 1e-6


class EnrolmentError(ValueError):
    """The enrolment data cannot recalibrate the bundle: unknown gestures, too few repetitions,
    rows of several people or of someone else."""


def _gestures(known: Sequence[str]) -> list[str]:
    return [str(g) for g in known if str(g) != NONE]


def check_enrolment(labels: Sequence[str], participants: Sequence[str] | None, known: Sequence[str], min_reps: int,
                    user: str | None = None) -> str | None:
    """The person an enrolment is of, after checking its rows; EnrolmentError naming every problem.

    ``labels``: the gesture of each row (``"none"`` rows are ignored); ``participants``: the
    participant of each row (None: the data names nobody); ``known``: the bundle's classes. Refused:
    a gesture the bundle does not know, fewer than ``min_reps`` repetitions of any gesture of
    ``known``, rows of more than one participant, a participant other than ``user``. Returns the
    participant (``user`` where the data names nobody; None where neither does).
    """
    if not isinstance(min_reps, (int, np.integer)) or isinstance(min_reps, bool) or min_reps < 1:
        raise EnrolmentError(f"min_reps: must be an integer >= 1, got {min_reps!r}")
    labels = [str(v) for v in labels]
    gestures = _gestures(known)
    problems = []
    who: str | None = user
    if participants is not None:
        if len(participants) != len(labels):
            raise EnrolmentError(f"{len(participants)} participants for {len(labels)} rows")
        people = sorted({str(p) for p in participants})
        if len(people) > 1:
            problems.append(f"rows of {len(people)} participants ({', '.join(people)}); enrol one person at a time")
        elif people and user is not None and people[0] != user:
            problems.append(f"the rows are of participant {people[0]}, not of {user}")
        elif people:
            who = people[0]
    unknown = sorted({g for g in labels if g != NONE} - set(gestures))
    if unknown:
        problems.append(f"gesture(s) {', '.join(unknown)} unknown to the bundle (it knows {', '.join(gestures)})")
    counts = Counter(g for g in labels if g != NONE)
    short = [f"{g} {counts.get(g, 0)}" for g in gestures if counts.get(g, 0) < min_reps]
    if short:
        problems.append(f"fewer than {min_reps} repetitions of {len(short)} gesture(s): {', '.join(short)}")
    if problems:
        raise EnrolmentError("enrolment refused: " + "; ".join(problems))
    return who


def _objective(theta: np.ndarray, f: np.ndarray, onehot: np.ndarray, rows: np.ndarray, l2: float):
    """Mean cross-entropy + l2 * (||W - I||^2 + ||b||^2) and its gradient in the free rows ``rows``."""
    n, k = f.shape
    m = len(rows)
    w = np.eye(k)
    b = np.zeros(k)
    w[rows] = theta[:m * k].reshape(m, k)
    b[rows] = theta[m * k:]
    z = f @ w.T + b
    z -= z.max(axis=1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
    dw, db = w[rows] - np.eye(k)[rows], b[rows]
    loss = -(onehot * logp).sum() / n + l2 * ((dw ** 2).sum() + (db ** 2).sum())
    g = (np.exp(logp) - onehot) / n  # d mean CE / dz
    grad_w = g[:, rows].T @ f + 2 * l2 * dw
    grad_b = g[:, rows].sum(axis=0) + 2 * l2 * db
    return loss, np.concatenate([grad_w.ravel(), grad_b])


def fit_recalibration(prob: np.ndarray, y: np.ndarray, l2: float = ENROLL_L2) -> tuple[np.ndarray, np.ndarray]:
    """(W (K, K), b (K,)) of the recalibration p' = softmax(W log p + b) of answers ``prob`` (N, K)
    with true classes ``y`` (N,) (module docstring); L-BFGS from the identity. Classes without a
    row keep the identity row (W e_k, b_k = 0)."""
    prob = np.asarray(prob, np.float64)
    y = np.asarray(y)
    if prob.ndim != 2 or y.shape != (len(prob),):
        raise ValueError(f"fit_recalibration: prob (N, K) and y (N,), got {prob.shape} and {y.shape}")
    n, k = prob.shape
    if not np.isfinite(prob).all():
        raise ValueError("fit_recalibration: the answers are not all finite")
    if n and (not np.issubdtype(y.dtype, np.integer) or y.min() < 0 or y.max() >= k):
        raise ValueError(f"fit_recalibration: y must be class indices in [0, {k})")
    if not (np.isfinite(l2) and l2 >= 0):
        raise ValueError(f"fit_recalibration: l2 must be >= 0, got {l2}")
    w, b = np.eye(k), np.zeros(k)
    if n == 0:
        return w, b
    rows = np.unique(y)
    f = np.log(np.clip(prob, PROB_FLOOR, None))
    onehot = np.eye(k)[y]
    theta0 = np.concatenate([w[rows].ravel(), b[rows]])
    res = minimize(_objective, theta0, args=(f, onehot, rows, float(l2)), jac=True, method="L-BFGS-B",
                   options={"maxiter": 500, "gtol": 1e-8})
    m = len(rows)
    w[rows] = res.x[:m * k].reshape(m, k)
    b[rows] = res.x[m * k:]
    return w, b


def _copy(pipeline: Pipeline, calibration: dict[str, Any] | None, metadata: dict[str, Any]) -> Pipeline:
    """``pipeline`` on torch with another calibration and metadata (model and statistics shared)."""
    return Pipeline(pipeline.spec, pipeline.model, pipeline.classes, pipeline.enhancer, model_name=pipeline.model_name,
                    model_kwargs=pipeline.model_kwargs, enhancer_kwargs=pipeline.enhancer_kwargs,
                    confidence_threshold=pipeline.confidence_threshold, metadata=metadata, backend="torch",
                    num_threads=pipeline.num_threads, session_prior=pipeline.session_prior, calibration=calibration)


def _accuracy(prob: np.ndarray, y: np.ndarray) -> float:
    return float(np.mean(prob.argmax(axis=1) == y)) if len(y) else float("nan")


def enroll(pipeline: Pipeline, instances: Sequence, labels: Sequence[str], *, user: str,
           min_reps: int = ENROLL_MIN_REPS, prior_rows: float = 10.0, l2: float = ENROLL_L2) -> Pipeline:
    """A personal copy of ``pipeline`` whose answers are recalibrated on ``instances`` (each a list
    of PointCloud frames) of gestures ``labels`` by ``user`` (:func:`fit_recalibration`).

    The answers are the served ones without any calibration the bundle has (re-enrolling replaces
    it): an adaptive bundle's inputs are referenced to one session of all the usable instances
    (:meth:`Pipeline.new_session` with ``prior_rows``, each counted as its true gesture) and answered
    with that session's BatchNorm statistics (:func:`~waveman.train.adapt.session_batchnorm`), as
    ``serve --adapt online`` answers; that session's mean input is kept as the person's signature
    (``calibration["session_mean"]``: the runtime recalibrates only the sessions nearer to it than to
    the training statistics, :class:`~waveman.runtime.adapt.OnlineAdapter`). Unusable instances are
    dropped; too few usable repetitions left is an EnrolmentError saying how many were unusable. The
    metadata gains an ``"enrolment"`` entry: user, repetitions, unusable, l2, and the accuracy on the
    enrolment rows before and after.
    """
    labels = [str(v) for v in labels]
    if len(labels) != len(instances):
        raise EnrolmentError(f"{len(instances)} instances for {len(labels)} labels")
    if not isinstance(user, str) or not user.strip():
        raise EnrolmentError(f"user: must be a non-empty string, got {user!r}")
    check_enrolment(labels, None, pipeline.classes, min_reps, user)
    feats = [pipeline.featurize(frames) for frames in instances]
    ok = [i for i, f in enumerate(feats) if f.usable and labels[i] != NONE]
    bad = Counter(feats[i].reason or "unusable" for i in range(len(feats)) if not feats[i].usable)
    try:
        check_enrolment([labels[i] for i in ok], None, pipeline.classes, min_reps, user)
    except EnrolmentError as exc:
        why = ", ".join(f"{n} {r}" for r, n in bad.most_common())
        raise EnrolmentError(f"{sum(bad.values())} of {len(feats)} enrolment instances were unusable ({why}); "
                             f"{exc}") from None
    raw = _copy(pipeline, None, pipeline.metadata)
    x = np.stack([feats[i].x for i in ok])
    model, session_mean = None, None
    y = np.array([pipeline.classes.index(labels[i]) for i in ok])
    if raw.adaptive:  # answered as `serve --adapt online` answers a session of these instances
        session = raw.new_session(prior_rows, capacity=len(ok))
        for row, label in zip(x, y):
            session.add(row, int(label))
        x = session.prepare(x)
        model = session_batchnorm(raw.model, x, prior_rows)
        session_mean = session.current_mean()  # the person's signature: which sessions are theirs
    prob = raw.probabilities(x, model=model)
    w, b = fit_recalibration(prob, y, l2)
    reps = Counter(labels[i] for i in ok)
    repetitions = {g: int(reps.get(g, 0)) for g in pipeline.labels}
    calibration = {"weight": w, "bias": b, "user": user, "repetitions": repetitions, "l2": float(l2),
                   "session_mean": session_mean}
    personal = _copy(pipeline, calibration, pipeline.metadata)
    personal.metadata["enrolment"] = {
        "user": user, "repetitions": repetitions, "unusable": int(sum(bad.values())), "min_reps": int(min_reps),
        "l2": float(l2), "prior_rows": float(prior_rows) if raw.adaptive else None,
        "accuracy_before": _accuracy(prob, y), "accuracy_after": _accuracy(personal.recalibrate(prob), y)}
    return personal
