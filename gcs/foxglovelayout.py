"""``gcs layout``: a Foxglove layout for a fleet's flights, live or recorded.

It opens on a 3-D view of the fleet (vehicles, setpoints, live zones, the mission's polytope,
the plan's desired positions and zones), the map of the vehicles' fixes, a plot of every
agent's distance to its plan (``/fleet/tracking``), one follower's weights beside the plan's,
the event log, and buttons for ``hold`` and ``resume`` (the live view's services). Built with
the SDK's own layout types (``foxglove.layouts``), so the file is in the format Foxglove reads;
``deploy/foxglove-layout.json`` is this for the default mission (a test keeps it so).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fleet.fleetfile import Fleet, load
from gcs.console import FLEET_HELP

#: The follower whose weights the layout plots unless told (the paper's Fig. 7).
DEFAULT_WEIGHTS_AGENT = 41


def layout_json(fleet: Fleet, weights_agent: int = DEFAULT_WEIGHTS_AGENT) -> str:
    """The layout of ``fleet``'s flights as JSON text (Foxglove's "Import from file").

    Raises:
        ValueError: ``weights_agent`` is not one of the fleet's followers.
    """
    import foxglove.layouts as fl

    net = fleet.network
    if not net.first_follower <= weights_agent <= net.n_agents:
        raise ValueError(
            f"--weights-agent {weights_agent} is not a follower of fleet {fleet.name} "
            f"(followers are {net.first_follower}-{net.n_agents})"
        )
    nbrs = net.neighbours_of(weights_agent)
    row = weights_agent - 1
    weights = []
    for k, j in enumerate(nbrs):
        weights.append(fl.PlotSeries(value=f"/fleet/tracking.agents[{row}].weights[{k}]", label=f"w {j}"))
        weights.append(
            fl.PlotSeries(value=f"/fleet/tracking.agents[{row}].desired_weights[{k}]", label=f"w {j} planned")
        )
    scene_topics = {
        topic: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
        for topic in ("/scene/fleet", "/scene/mission", "/scene/ground_truth")
    }
    three_d = fl.ThreeDeePanel(
        title="fleet (map frame)",
        config=fl.ThreeDeeConfig(follow_tf="map", topics=scene_topics),
    )
    first_fix = f"/location/{net.first_follower}"
    map_panel = fl.MapPanel(title="fixes", config=fl.MapConfig(follow_topic=first_fix, zoom_level=19))
    errors = fl.PlotPanel(
        title="every agent's distance to its plan (m)",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(
                    value="/fleet/tracking.agents[:].error_m", label="agent", array_expansion="byIndex"
                ),
                fl.PlotSeries(value="/fleet/tracking.max_error_m", label="worst"),
            ],
            y_axis_label="m",
            show_legend=False,
        ),
    )
    weights_panel = fl.PlotPanel(
        title=f"agent {weights_agent}'s weights and the plan's",
        config=fl.PlotConfig(paths=weights, show_legend=True),
    )
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log"))
    buttons = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(
                content=fl.ServiceCallPanel(
                    title=verb,
                    config=fl.ServiceCallConfig(
                        service_name=verb, request_payload="{}", button_text=verb, timeout_seconds=10
                    ),
                )
            )
            for verb in ("hold", "resume")
        ],
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=map_panel),
            fl.SplitItem(proportion=2, content=errors),
            fl.SplitItem(proportion=2, content=weights_panel),
            fl.SplitItem(proportion=2, content=events),
            fl.SplitItem(proportion=1, content=buttons),
        ],
    )
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=right)],
        )
    )
    return layout.to_json() + "\n"


def cmd_layout(args: argparse.Namespace) -> int:
    """``gcs layout``: write the layout file. Returns the exit code."""
    fleet = load(args.fleet)
    text = layout_json(fleet, args.weights_agent)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    from fleet.atomicfile import write_atomic

    write_atomic(args.out, text.encode())
    print(f"gcs layout: {args.out} (Foxglove: Layouts → Import from file)", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gcs layout`` to ``sub``."""
    p = sub.add_parser(
        "layout",
        help="write a Foxglove layout for the fleet's flights",
        description=(
            "Write a Foxglove layout: a 3-D view of the fleet, the map, every agent's distance to its plan, one "
            "follower's weights beside the plan's, the event log and hold/resume buttons. Import it in Foxglove "
            "(Layouts → Import from file), then open a live view, gcs log serve or a log file."
        ),
    )
    p.add_argument("--fleet", type=Path, default=None, help=FLEET_HELP)
    p.add_argument(
        "--weights-agent",
        type=int,
        default=DEFAULT_WEIGHTS_AGENT,
        metavar="ID",
        help=f"the follower whose weights are plotted (default {DEFAULT_WEIGHTS_AGENT})",
    )
    p.add_argument(
        "--out", type=Path, default=None, metavar="FILE.json", help="where to write it (default stdout)"
    )
    p.set_defaults(func=cmd_layout)
