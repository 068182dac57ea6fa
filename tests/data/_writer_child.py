"""Child process for the crash-safety tests: writes episodes, then is killed (see test_storage.py)."""

import os
import signal
import sys
import time

import numpy as np

from onetwovla.data import storage
from onetwovla.data.synthetic import long_horizon_annotation, random_frames


def main(root: str, mode: str) -> None:
    rng = np.random.default_rng(0)
    w = storage.DemoWriter.create(root, storage.demo_features(16, max_objects=2, object_dim=4))
    for ep in range(0 if mode == "first_episode" else 2):
        arr = random_frames(20 + ep, rng, image_size=16, max_objects=2, object_dim=4)
        w.add_episode(arr, long_horizon_annotation(ep, 20 + ep))
    arr = random_frames(24, rng, image_size=16, max_objects=2, object_dim=4)
    if mode in ("mid_episode", "first_episode"):
        for i in range(24):
            w.add_frame(
                {c: arr["images"][i, j] for j, c in enumerate(w.cameras)},
                arr["proprio"][i],
                arr["action"][i],
                "task",
                arr["objects"][i],
            )
        print("READY", flush=True)
        while True:
            time.sleep(0.1)
    elif mode == "mid_commit":
        real = storage._write_commit

        def die(*a, **k):  # the parquet footers, info.json and annotations are written; commit.json is not
            os.kill(os.getpid(), signal.SIGKILL)
            return real(*a, **k)

        storage._write_commit = die
        print("READY", flush=True)
        w.add_episode(arr, long_horizon_annotation(2, 24))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
