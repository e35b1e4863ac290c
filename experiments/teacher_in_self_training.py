"""The raw view as a teacher of the runtime's self-training, measured on streams (not adopted).

    python experiments/teacher_in_self_training.py STUDENT.wvm TEACHER.wvm PATH/mhomeges --out OUT \
        [--users 813,816,820,821] [--distances 2.55,2.7,2.85,3]

STUDENT is a bundle of ``waveman train --recipe real``; TEACHER the raw pipeline trained the same way
on the same file (``waveman train --recipe real --method baseline``). The online adapter
(``waveman.runtime.adapt``) self-trains as served, except that its pseudo-labels come from the
product of the student's answers and the teacher's, as the offline co-training draws them
(``adapt="co-pooled"``): the teacher reads each remembered segment in its own view, centred on the
segment's session, with AdaBN on it. Scored as ``waveman evaluate recordings --mode stream --adapt
online``; prints the figures of results.json.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from waveman.evaluate import recording_streams
from waveman.pipeline import load_pipeline
from waveman.runtime import adapt as runtime_adapt
from waveman.train.adapt import adapt_batchnorm


def teacher_adapter(teacher):
    """An OnlineAdapter whose self-training multiplies ``teacher``'s probabilities into its answers."""

    class TaughtAdapter(runtime_adapt.OnlineAdapter):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.teacher_inputs: dict[int, np.ndarray | None] = {}  # id of a remembered input -> teacher's

        def predict(self, frames):
            n = len(self.memory)
            last = self.memory[-1][1] if self.memory else None
            out = super().predict(frames)
            if self.memory and (len(self.memory) != n or self.memory[-1][1] is not last):
                f = teacher.featurize(frames)
                self.teacher_inputs[id(self.memory[-1][1])] = f.x if f.usable else None
                alive = {id(x) for _, x in self.memory}
                self.teacher_inputs = {k: v for k, v in self.teacher_inputs.items() if k in alive}
            return out

        def _teacher_prob(self, rows):
            prob = np.ones((len(rows), len(self.pipeline.classes)))
            ok = [j for j, x in enumerate(rows) if x is not None]
            if len(ok) < 2:
                return prob
            st = teacher.new_session(self.config.prior_rows, len(ok))
            st.class_means = None
            for j in ok:
                st.add(rows[j])
            xt = st.prepared_inputs()
            with torch.no_grad():
                m = adapt_batchnorm(teacher.model, xt)
                prob[ok] = torch.softmax(m(torch.from_numpy(np.ascontiguousarray(xt, np.float32))), 1).numpy()
            return prob

        def _self_train(self):
            groups: dict[int, list] = {}
            for i, x in self.memory:
                if i in self.sessions:
                    groups.setdefault(i, []).append(self.teacher_inputs.get(id(x)))
            priors = [self._teacher_prob(v) for v in groups.values()]
            real = runtime_adapt.self_train_pooled
            runtime_adapt.self_train_pooled = lambda *a, **k: real(*a, **k, priors=priors)
            try:
                super()._self_train()
            finally:
                runtime_adapt.self_train_pooled = real

    return TaughtAdapter


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("student")
    ap.add_argument("teacher")
    ap.add_argument("data")
    ap.add_argument("--out", required=True)
    ap.add_argument("--users", default="813,816,820,821")
    ap.add_argument("--distances", default="2.55,2.7,2.85,3")
    a = ap.parse_args()
    teacher = load_pipeline(a.teacher, threads=1)
    if teacher.classes != load_pipeline(a.student, threads=1).classes:
        raise SystemExit("the teacher's classes differ from the student's")
    recording_streams.OnlineAdapter = teacher_adapter(teacher)
    r = recording_streams.evaluate_recording_streams(a.student, a.data, a.out, adapt="online", progress=False,
                                                     distances=[float(d) for d in a.distances.split(",")],
                                                     users=a.users.split(","))
    print(json.dumps({k: r[k] for k in ("accuracy", "n", "outcomes", "per_user")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
