"""Figures of the fuzzy controllers (matplotlib imported lazily, Agg backend).

The paper's figures 9 and 10 are the output surfaces of the brake and accelerator
controllers over (speed difference, acceleration); :func:`plot_control_surfaces` draws ours.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.fuzzy import AcceleratorFuzzyController, BrakeFuzzyController, SugenoController

__all__ = ["plot_control_surfaces", "control_surface"]


def control_surface(
    controller: SugenoController, n: int = 81, speed_range=None, accel_range=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid ``(speed difference (n, n) [m/s], acceleration (n, n) [m/s^2], output (n, n))``.

    The default ranges span the part of each universe where the sets change (the outer
    shoulders are flat beyond it).
    """
    e_var, a_var = controller.speed_difference, controller.acceleration
    if speed_range is None:
        speed_range = (e_var.sets[0].c - 0.1, e_var.sets[-1].b + 0.1)
    if accel_range is None:
        accel_range = (a_var.sets[0].c - 0.5, a_var.sets[-1].b + 0.5)
    e, a = np.meshgrid(np.linspace(*speed_range, n), np.linspace(*accel_range, n))
    return e, a, controller.evaluate(e, a)


def plot_control_surfaces(path) -> list[Path]:
    """Draw the brake (figure 9) and accelerator (figure 10) surfaces into directory ``path``.

    Writes ``brake_surface.png`` and ``accelerator_surface.png``; returns their paths.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(path)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for controller, fname, title, azim in (
        (BrakeFuzzyController(), "brake_surface.png", "Brake (Table 2)", -125),
        # Seen from the other side: its high ground is where the car is too slow.
        (AcceleratorFuzzyController(), "accelerator_surface.png", "Accelerator (Table 3)", 55),
    ):
        e, a, z = control_surface(controller)
        fig = plt.figure(figsize=(7.0, 5.2))
        ax = fig.add_subplot(projection="3d")
        ax.plot_surface(e, a, z, cmap="viridis", linewidth=0, antialiased=True)
        ax.set_xlabel("speed difference, current - desired [m/s]")
        ax.set_ylabel("acceleration [m/s$^2$]")
        ax.set_zlabel(f"{controller.name} pedal")
        ax.set_title(f"{title}: Sugeno output surface")
        ax.view_init(elev=28, azim=azim)
        fig.tight_layout()
        target = out_dir / fname
        fig.savefig(target, dpi=110)
        plt.close(fig)
        written.append(target)
    return written
