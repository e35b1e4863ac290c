"""Write the reject motions of a simulated twin alone to a dataset file, to train on them beside
real recordings (docs/tried.md, "Online adaptation and enrolment"):

    python experiments/twin_rejects_only.py data/twin.h5 data/twin-rejects.h5
    waveman train --data data/twin-rejects.h5 --data data/mhomeges-near.h5 --out runs/real-tr
"""

import sys

import numpy as np

from waveman.io.dataset import open_dataset, write_dataset

src, dst = sys.argv[1], sys.argv[2]
ds = open_dataset(src, in_memory=False)
rows = np.flatnonzero(np.asarray(ds.meta["kind"]).astype(str) == "reject")
write_dataset(dst, (ds[int(i)] for i in rows), radar_config=ds.radar_config, attrs={"source": f"reject motions of {src}"})
print(f"{dst}: {len(rows)} reject motions")
