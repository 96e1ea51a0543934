"""Training's bookkeeping (controller/rl/train.py): metrics.csv, the progress bar, curve.png."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

_BASE_COLUMNS = ("phase", "iteration", "env_steps", "wall_s", "reward_per_step", "episode_length_s", "falls",
                 "bc_loss", "beta", "value_loss", "surrogate_loss", "noise_std", "learning_rate")


class Metrics:
    """metrics.csv: one row per iteration; columns fixed by the first write."""

    def __init__(self, path: Path, term_names: list[str]):
        self.path = path
        self.columns = list(_BASE_COLUMNS) + [f"r_{n}" for n in term_names]

    def rows(self) -> list[dict]:
        if not self.path.is_file():
            return []
        with self.path.open() as fh:
            return list(csv.DictReader(fh))

    def keep(self, phase: str, last_iteration: int) -> None:
        """Drop rows past a checkpoint (a resumed phase writes them again)."""
        rows = [r for r in self.rows() if not (r["phase"] == phase and int(r["iteration"]) > last_iteration)]
        if phase == "bc":
            rows = [r for r in rows if r["phase"] == "bc"]
        self._write(rows)

    def _write(self, rows: list[dict]) -> None:
        with self.path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)

    def add(self, row: dict) -> None:
        new = not self.path.is_file()
        with self.path.open("a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})

    def totals(self) -> tuple[int, float]:
        """(env steps, wall seconds) of the rows kept."""
        rows = self.rows()
        return (int(float(rows[-1]["env_steps"])), float(rows[-1]["wall_s"])) if rows else (0, 0.0)


class Progress:
    """A rich progress bar over both phases (or nothing)."""

    def __init__(self, enabled: bool, total: int, done: int):
        self.bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                TimeRemainingColumn(), console=Console(file=sys.stderr))
            self.task = self.bar.add_task("training", total=max(total, 1), completed=done)
            self.bar.start()

    def update(self, row: dict) -> None:
        if self.bar is None:
            return
        main = " ".join(f"{k}={row.get('r_' + k, math.nan):.3f}" for k in ("a_x_tracking", "m_psi_tracking", "m_theta_tracking"))
        extra = f"loss={row['bc_loss']:.4f} beta={row['beta']:.2f}" if row["phase"] == "bc" else f"std={row['noise_std']:.3f}"
        self.bar.update(self.task, advance=1, description=(
            f"{row['phase']} {row['iteration']:>4} r/step={row['reward_per_step']:.4f} ep={row['episode_length_s']:.1f}s "
            f"falls={row['falls']} {main} {extra}"))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def plot_curve(rows: list[dict], path: Path) -> Path:
    """curve.png: reward per step and the BC loss per iteration, both phases on one axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(rows))
    reward = np.array([float(r["reward_per_step"]) for r in rows]) if rows else np.zeros(0)
    loss = np.array([float(r["bc_loss"]) if r.get("bc_loss") not in ("", None) else math.nan for r in rows])
    n_bc = sum(r["phase"] == "bc" for r in rows)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(x, reward, color="tab:blue", label="reward per policy step")
    ax.set_xlabel("iteration (behaviour cloning, then PPO)")
    ax.set_ylabel("mean reward per step", color="tab:blue")
    if n_bc:
        ax.axvline(n_bc - 0.5, color="grey", ls="--", lw=1)
        ax2 = ax.twinx()
        ax2.semilogy(x[:n_bc], loss[:n_bc], color="tab:red", label="BC loss (MSE)")
        ax2.set_ylabel("BC loss (action MSE)", color="tab:red")
    ax.set_title("Go2-W RL low level: DAgger of the model-based teacher, then PPO")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
