"""Draw docs/figures/hands_<hand>.png: each shipped hand open and closed on its object.

Run: ``python tools/hand_figures.py``. Side views: the T42 in its finger plane (palm x, z);
Model O projected on the palm y-z plane (the fingers face the thumb along y).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from underhand_cli.model.hand import UP
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import fingertip_markers
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.closing import close_on_object, parse_object
from underhand_cli.sim.hardware import DEFAULT_OBJECTS, SQUEEZE_TENSION_N

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"


def _finger_points(hand, c):
    """Per finger: base, distal pivot, pad centre, tip (palm frame, m)."""
    out = []
    for f, finger in enumerate(hand.fingers):
        tp, td = c[2 * f], c[2 * f + 1]
        base = finger.base_in_palm
        flex = finger.flex_in_palm
        knee = base + finger.proximal_length * (np.sin(tp) * flex + np.cos(tp) * UP)
        phi = tp + td
        along = np.sin(phi) * flex + np.cos(phi) * UP
        tip = knee + finger.fingertip_length * along
        out.append(np.stack([base, knee, tip]))
    return out


def main() -> None:
    for name in ("t42", "model_o"):
        hand = load_hand(name)
        obj = parse_object(DEFAULT_OBJECTS[name])
        grasp = close_on_object(
            MotionModel(hand, backend="numpy"),
            obj,
            np.random.default_rng(0),
            squeeze_tension=SQUEEZE_TENSION_N,
        )
        open_c = np.concatenate(
            [
                [
                    float(np.clip(f.rest[0], *f.limits[0])),
                    float(np.clip(f.rest[1], *f.limits[1])),
                ]
                for f in hand.fingers
            ]
        )
        i, j = (0, 2) if name == "t42" else (1, 2)
        fig, axes = plt.subplots(1, 2, figsize=(9, 4.5), sharey=True)
        for ax, c, label in (
            (axes[0], open_c, "open: tendons slack, springs hold each joint on its stop"),
            (
                axes[1],
                grasp.config,
                f"closed on {obj.name} ({obj.size * 1e3:.0f} mm), {SQUEEZE_TENSION_N:g} N",
            ),
        ):
            for f, pts in enumerate(_finger_points(hand, c)):
                ax.plot(pts[:, i] * 1e3, pts[:, j] * 1e3, "o-", lw=3, label=hand.fingers[f].name)
            m = fingertip_markers(
                hand.with_contacts(grasp.contacts) if c is grasp.config else hand, c[None]
            )[0]
            ax.plot(m[:, i] * 1e3, m[:, j] * 1e3, "k*", ms=9, label="fingertip markers")
            ax.axhline(0.0, color="0.5", lw=1)
            ax.set_title(label, fontsize=9)
            ax.set_xlabel(f"palm {'xyz'[i]} (mm)")
            ax.set_aspect("equal")
            ax.grid(True, lw=0.3)
        axes[0].set_ylabel("palm z (mm)")
        axes[1].legend(fontsize=7, loc="lower right")
        fig.suptitle(
            f"{name}: proximal stop {hand.fingers[0].limits[0, 0]:g} rad, spring rest "
            f"{hand.fingers[0].rest[0]:g} rad (preloaded); grasp c = "
            + " ".join(f"{v:+.2f}" for v in grasp.config),
            fontsize=9,
        )
        fig.tight_layout()
        fig.savefig(OUT / f"hands_{name}.png", dpi=110)
        plt.close(fig)
        print(OUT / f"hands_{name}.png")


if __name__ == "__main__":
    main()
