"""Does a personal bundle forget the others? Enrol one participant with their first K repetitions of
every gesture at one distance (``waveman.train.enroll.enroll``), then stream the other participants
through the personal bundle with ``--adapt online`` (docs/results.md, "Real recordings, streamed"):

    python experiments/personal_on_others.py BUNDLE PATH/mhomeges --user 820 --distance 3 \\
        --others 813,816,821 --out reports/personal-on-others

Compare with the base bundle on the same streams (``waveman evaluate recordings --mode stream
--adapt online --model BUNDLE --users 813,816,821 --distances 2.55,2.7,2.85,3``).
"""

import argparse
from pathlib import Path

from waveman.evaluate.recording_streams import evaluate_recording_streams
from waveman.io import mhomeges
from waveman.io.import_cli import ServedCut
from waveman.pipeline import Pipeline
from waveman.train.enroll import enroll

ap = argparse.ArgumentParser()
ap.add_argument("bundle")
ap.add_argument("data")
ap.add_argument("--user", required=True)
ap.add_argument("--distance", type=float, required=True)
ap.add_argument("--others", required=True)
ap.add_argument("--k", type=int, default=3)
ap.add_argument("--distances", default="2.55,2.7,2.85,3")
ap.add_argument("--out", required=True)
a = ap.parse_args()
recs = [r for r in mhomeges.scan(a.data) if r.user == a.user and abs(r.distance_m - a.distance) < 1e-6]
instances, labels = [], []
for r in recs:  # the first K repetitions, as the runtime cuts them (one segment each)
    first = {}
    for i, frames in ServedCut().repetitions(r):
        first.setdefault(i, frames)
    for frames in list(first.values())[:a.k]:
        instances.append(frames)
        labels.append(r.gesture)
out = Path(a.out)
out.mkdir(parents=True, exist_ok=True)
personal = enroll(Pipeline.load(a.bundle), instances, labels, user=f"U{a.user}", min_reps=a.k).save(out / "personal.wvm")
res = evaluate_recording_streams(personal, a.data, out, users=a.others.split(","),
                                 distances=[float(d) for d in a.distances.split(",")], progress=False, adapt="online")
print(f"personal bundle of U{a.user} on {a.others}: {res['accuracy']:.1%} over {res['n']} repetitions")
