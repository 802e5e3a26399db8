"""Draw the cutting frame, the tooth angle and the paper's frame (models/chatter/frames.png).

    python -m sweep_models.chatter.draw_frames [out.png]
"""
from __future__ import annotations

import math
import sys
from pathlib import Path


def draw(path: str | Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Arc, Circle, FancyArrowPatch, Wedge

    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.set_aspect("equal")
    ax.axis("off")
    R = 1.0
    # material: a down-milling cut (immersion 0.5) takes the -Y half in front of the tool
    ax.add_patch(Wedge((0, 0), R, -90, 0, color="#f2d7a6", alpha=0.8, label="cut arc, down milling, a_e/D = 0.5"))
    ax.add_patch(Circle((0, 0), R, fill=False, lw=1.5))

    def arrow(x, y, dx, dy, color, text, tx, ty, lw=2.0):
        ax.add_patch(FancyArrowPatch((x, y), (x + dx, y + dy), arrowstyle="-|>", mutation_scale=16, lw=lw,
                                     color=color))
        ax.text(tx, ty, text, color=color, fontsize=11, ha="center", va="center")

    arrow(0, 0, 1.75, 0, "C0", "X = feed\n(feed_dir_deg from x_w)", 2.05, -0.28)
    arrow(0, 0, 0, 1.75, "C0", "Y = Z x X", 0.0, 1.95)
    ax.text(-0.2, -0.2, "Z (out of the\nworkpiece, to\nthe spindle)", color="C0", fontsize=9, ha="right", va="top")
    ax.plot([0], [0], "o", color="C0")
    arrow(0, 0, 0, -1.45, "0.55", "X_p (paper) = -Y", 0.62, -1.55, lw=1.2)
    arrow(0, 0, 1.25, 0.0, "0.55", "", 0, 0, lw=1.2)
    ax.text(1.05, 0.16, "Y_p (paper) = X", color="0.45", fontsize=9)
    # tooth at phi, measured from +Y towards +X
    phi = math.radians(55)
    tx, ty = R * math.sin(phi), R * math.cos(phi)
    ax.plot([0, tx], [0, ty], color="C3", lw=1.5)
    ax.plot([tx], [ty], "s", color="C3", ms=8)
    ax.add_patch(Arc((0, 0), 0.8, 0.8, theta1=90 - math.degrees(phi), theta2=90, color="C3", lw=1.5))
    ax.text(0.22, 0.5, "phi", color="C3", fontsize=11)
    ax.text(tx + 0.08, ty + 0.1, "tooth j: r = (sin phi, cos phi)\nh = f_z sin phi", color="C3", fontsize=9)
    # rotation: clockwise seen from the spindle (+Z)
    ax.add_patch(FancyArrowPatch((-0.85 * R, 0.75 * R), (-0.3 * R, 1.12 * R), connectionstyle="arc3,rad=-0.35",
                                 arrowstyle="-|>", mutation_scale=14, color="k"))
    ax.text(-1.25, 1.05, "cutter turns\nclockwise (M03)", fontsize=9, ha="center")
    ax.text(0.0, 1.12, "phi = 0: up milling\nenters", fontsize=8, ha="left", va="bottom", color="C2")
    ax.text(0.0, -1.1, "phi = pi: down milling exits", fontsize=8, ha="left", va="top", color="C2")
    ax.text(-2.2, -1.95, "Full slot, N teeth, depth a, feed per tooth c: mean F_X = -N a c K_rc / 4,\n"
                         "mean F_Y = +N a c K_tc / 4 (cutting.py, tests/test_chatter_criterion.py)",
            fontsize=8.5, ha="left")
    ax.legend(loc="lower left", fontsize=8, frameon=False, bbox_to_anchor=(0.0, 0.08))
    ax.set_xlim(-2.3, 2.7)
    ax.set_ylim(-2.1, 2.2)
    ax.set_title("Cutting frame (view from the spindle) and the paper's frame", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    draw(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).with_name("frames.png"))
