"""Where the physical hand touches its object, against the hand file's contact points.

Run: ``python benchmarks/contact_offsets.py`` (a few seconds). For every grasp of the
Table 1 protocol (``benchmarks/table1.py``: its objects, 5 grasps each, the same seeds) the
simulated physical hand is closed on the object (``underhand_cli/sim/closing.py``) and
each finger touches it where its pad meets it; the estimator's model puts every contact at
the hand file's point instead. Printed per hand: the mean and std of the difference, per
contact, in the distal link's frame (mm), and the median and largest distance. This is model
error the estimator does not know (``docs/estimator.md``, "Known limitations").
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.hardware import SimulatedHand, noise_profile

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table1 import OBJECTS


def main() -> None:
    for hand_name, objects in OBJECTS.items():
        hand = load_hand(hand_name)
        nominal = MotionModel(hand).arrays.contact_local
        diffs = []
        for i, spec in enumerate(objects.values()):
            for g in range(5):
                rng = np.random.default_rng([1000 * i + g, 11])
                sim = SimulatedHand(hand, noise_profile("none"), rng, spec=spec, joint_stops=True)
                diffs.append(sim.model.arrays.contact_local - nominal)
        d = 1000.0 * np.array(diffs)  # (grasps, contacts, 3) mm
        dist = np.linalg.norm(d, axis=2)
        points = np.round(1000 * nominal, 2).tolist()
        print(f"{hand_name}: {len(d)} grasps, hand-file contacts (mm) {points}")
        print(f"  mean difference per contact (mm): {np.round(d.mean(axis=0), 2).tolist()}")
        print(f"  std per contact (mm):             {np.round(d.std(axis=0), 2).tolist()}")
        print(f"  distance: median {np.median(dist):.2f} mm, largest {dist.max():.2f} mm")


if __name__ == "__main__":
    main()
