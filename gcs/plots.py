"""PNG figures of a plan and a flight, in the style of the paper's figures.

Every function takes plain arrays, so the dry run and the log review draw the same figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from covernet.network import ROLE_FOLLOWER, Network
from covernet.planning import Plan
from covernet.simulate import Flight
from covernet.targets import Targets

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DPI = 130


def _pyplot():
    """matplotlib's pyplot on the Agg backend, imported on the first figure: it takes about a
    second, and most commands draw nothing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Figure, path: Path) -> Path:
    plt = _pyplot()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def map_figure(
    path: Path,
    boundary_xy: np.ndarray,
    targets_xy: np.ndarray,
    intensity: np.ndarray,
    zones_xy: np.ndarray,
    desired_xy: np.ndarray,
    n_leaders: int,
    tracks_xy: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """The fleet map: targets by intensity, desired zones, desired and final positions, tracks.

    Args:
        boundary_xy: ``(N_B, 2)`` leading polygon; targets_xy ``(H, 2)``; intensity ``(H,)``;
        zones_xy: ``(N_F, n+1, 2)`` desired zones; desired_xy ``(N, 2)``;
        tracks_xy: ``(T, N, 2)`` flown positions, or None for a plan.
    """
    from matplotlib.collections import LineCollection, PolyCollection

    fig, ax = _pyplot().subplots(figsize=(8.0, 7.2))
    ring = np.vstack([boundary_xy, boundary_xy[:1]])
    ax.plot(ring[:, 0], ring[:, 1], color="0.2", lw=1.2, label="leading polygon")
    ax.add_collection(
        PolyCollection(zones_xy, facecolors="none", edgecolors="tab:blue", linewidths=0.5, alpha=0.55)
    )
    sc = ax.scatter(
        targets_xy[:, 0], targets_xy[:, 1], c=intensity, s=6, cmap="Greens", vmin=0, vmax=1, label="targets"
    )
    fig.colorbar(sc, ax=ax, shrink=0.75, label="target intensity")
    if tracks_xy is not None and len(tracks_xy) > 1:
        segs = np.stack([tracks_xy[:-1], tracks_xy[1:]], axis=2)  # (T-1, N, 2, 2)
        ax.add_collection(LineCollection(segs.reshape(-1, 2, 2), colors="0.45", linewidths=0.5, alpha=0.6))
        ax.scatter(tracks_xy[0, :, 0], tracks_xy[0, :, 1], marker="s", s=10, color="0.5", label="start")
        ax.scatter(
            tracks_xy[-1, :, 0], tracks_xy[-1, :, 1], marker="x", s=28, color="k", label="final position"
        )
    ax.scatter(
        desired_xy[n_leaders:, 0], desired_xy[n_leaders:, 1], s=22, color="red", label="desired (followers)"
    )
    ax.scatter(
        desired_xy[:n_leaders, 0],
        desired_xy[:n_leaders, 1],
        s=40,
        color="tab:cyan",
        edgecolor="k",
        label="leaders",
    )
    for i, (x, y) in enumerate(desired_xy[:n_leaders], start=1):
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(title or "coverage map")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=8, framealpha=0.85)
    ax.autoscale_view()
    return _save(fig, path)


def error_figure(
    path: Path,
    t_s: np.ndarray,
    errors_m: np.ndarray,
    layers: np.ndarray,
    thresholds_m: Sequence[float] = (0.5, 0.1),
) -> Path:
    """The error envelope: the largest ``||r_i - p_i||`` over the fleet and per layer, log scale.

    Args:
        t_s: ``(T,)``; errors_m: ``(T, N)``; layers: ``(N,)`` layer of each agent (0 leaders).
    """
    fig, ax = _pyplot().subplots(figsize=(8.0, 4.6))
    floor = 1e-6
    for layer in np.unique(layers):
        cols = layers == layer
        name = "leaders" if layer == 0 else f"layer {layer}"
        ax.semilogy(t_s, np.maximum(errors_m[:, cols].max(axis=1), floor), lw=1.0, label=f"max, {name}")
    ax.semilogy(t_s, np.maximum(errors_m.max(axis=1), floor), color="k", lw=2.0, label="max, fleet")
    for thr in thresholds_m:
        ax.axhline(thr, color="0.5", ls="--", lw=0.8)
        ax.annotate(f"{thr} m", (t_s[-1], thr), fontsize=8, ha="right", va="bottom")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to desired position [m]")
    ax.set_title("error to the plan")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def positions_figure(
    path: Path,
    t_s: np.ndarray,
    positions: np.ndarray,
    desired: np.ndarray,
    agents: Sequence[int],
    setpoints: np.ndarray | None = None,
) -> Path:
    """The paper's Fig. 6: x and y of actual (solid) and desired (dashed) positions of agents.

    Args:
        t_s: ``(T,)``; positions: ``(T, N, 3)``; desired: ``(N, 3)`` the plan;
        agents: agent ids; setpoints: ``(T, N, 3)`` the tracked setpoints ``r_i,d(t)``.
    """
    agents = [a for a in agents if 1 <= a <= positions.shape[1]]
    fig, axes = _pyplot().subplots(
        len(agents), 2, figsize=(9.0, 2.2 * max(1, len(agents))), squeeze=False, sharex=True
    )
    for row, agent in enumerate(agents):
        for col, (axis, name) in enumerate(((0, "x"), (1, "y"))):
            ax = axes[row, col]
            ax.plot(t_s, positions[:, agent - 1, axis], color="k", lw=1.3, label="actual")
            if setpoints is not None:
                ax.plot(
                    t_s,
                    setpoints[:, agent - 1, axis],
                    color="tab:orange",
                    lw=0.8,
                    alpha=0.8,
                    label="setpoint $r_{i,d}(t)$",
                )
            ax.axhline(desired[agent - 1, axis], color="red", ls="--", lw=1.2, label="desired $p_i$")
            ax.set_ylabel(f"{name}$_{{{agent}}}$ [m]")
            ax.grid(True, alpha=0.3)
            if row == 0 and col == 1:
                ax.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("actual and desired positions")
    return _save(fig, path)


def weights_figure(
    path: Path,
    t_s: np.ndarray,
    weights: np.ndarray,
    desired: np.ndarray,
    neighbours: Sequence[int],
    agent: int,
) -> Path:
    """The paper's Fig. 7: one follower's weights against their desired values.

    Args:
        t_s: ``(T,)``; weights: ``(T, n+1)``; desired: ``(n+1,)``; neighbours: in-neighbour ids.
    """
    fig, ax = _pyplot().subplots(figsize=(8.0, 4.2))
    colors = _pyplot().rcParams["axes.prop_cycle"].by_key()["color"]
    for k, j in enumerate(neighbours):
        c = colors[k % len(colors)]
        ax.plot(t_s, weights[:, k], color=c, lw=1.4, label=f"$w_{{{agent},{j}}}(t)$")
        ax.axhline(desired[k], color=c, ls="--", lw=1.0, label=f"$\\varpi_{{{agent},{j}}}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("communication weight")
    ax.set_title(f"weights of agent {agent}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    return _save(fig, path)


#: The agents of the paper's Fig. 6 and Fig. 7.
PAPER_AGENTS = (13, 45, 51)
PAPER_WEIGHTS_AGENT = 41


def figure_agents(
    net: Network, agents: Sequence[int] | None = None, weights_agent: int | None = None
) -> tuple[list[int], int]:
    """The agents of positions.png and the follower of weights.png: those given, else the
    paper's where the fleet has them, else the first of the outermost layer.

    Raises:
        ValueError: an agent not in the fleet, or a weights agent that is a leader.
    """
    n = net.n_agents
    bad = [
        a
        for a in [*(agents or []), *([weights_agent] if weights_agent is not None else [])]
        if not 1 <= a <= n
    ]
    if bad:
        raise ValueError(f"agent {bad[0]} is not in this fleet (1..{n})")
    last = net.follower_ids[net.layer[net.first_follower :] == net.n_layers]
    chosen = list(agents or []) or [a for a in PAPER_AGENTS if a <= n] or [int(a) for a in last[:3]]
    w_agent = weights_agent or (
        PAPER_WEIGHTS_AGENT
        if PAPER_WEIGHTS_AGENT <= n and net.role(PAPER_WEIGHTS_AGENT) == ROLE_FOLLOWER
        else int(last[0])
    )
    if net.role(w_agent) != ROLE_FOLLOWER:
        raise ValueError(f"agent {w_agent} is a leader; leaders have no weights")
    return chosen, w_agent


def flight_figures(
    out: Path,
    plan: Plan,
    boundary_xy: np.ndarray,
    targets: Targets | None,
    flight: Flight,
    title: str,
    agents: Sequence[int] | None = None,
    weights_agent: int | None = None,
    shown: np.ndarray | None = None,
) -> list[Path]:
    """The figures of a flight against its plan, for the dry run and the log review alike:
    map.png, error.png, positions.png (the paper's Fig. 6) and weights.png (Fig. 7).

    Args:
        boundary_xy: ``(N_B, 2)`` the leading polygon; targets: the world's, or None.
        shown: ``(N,)`` bool, the agents drawn on the map and the error envelope (default all:
            a log may hold agents that never reported).

    Raises:
        ValueError: see :func:`figure_agents`.
    """
    net = plan.network
    chosen, w_agent = figure_agents(net, agents, weights_agent)
    keep = np.ones(net.n_agents, dtype=bool) if shown is None else shown
    t_xy = targets.positions[:, :2] if targets is not None else np.zeros((0, 2))
    intensity = targets.intensity if targets is not None else np.zeros(0)
    err = np.linalg.norm(flight.positions - plan.desired_positions[None], axis=-1)
    row = w_agent - net.first_follower
    return [
        map_figure(
            out / "map.png",
            boundary_xy,
            t_xy,
            intensity,
            plan.desired_zones()[..., :2],
            plan.desired_positions[:, :2],
            net.n_boundary + 1,
            flight.positions[:, keep, :2],
            title=title,
        ),
        error_figure(out / "error.png", flight.t_s, err[:, keep], net.layer[1:][keep]),
        positions_figure(
            out / "positions.png",
            flight.t_s,
            flight.positions,
            plan.desired_positions,
            chosen,
            flight.setpoints,
        ),
        weights_figure(
            out / "weights.png",
            flight.t_s,
            flight.weights[:, row],
            plan.desired_weights[row],
            net.neighbours_of(w_agent),
            w_agent,
        ),
    ]
