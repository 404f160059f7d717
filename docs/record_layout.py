"""A viewer layout for a recording of `--record` (docs/record.md).

    python docs/record_layout.py --vehicle 6 --at 10 --out layout.rbl
    rerun recording.rrd layout.rbl

The world large on the left; on the right one planning ego's forecast, cost and entropy maps
and the collision log. With --at the time panel loops over the half-second frame from that
time (how the screenshots in results/recordings/ show one frame). Needs `rerun-sdk` of the
Rust SDK's version (docs/record.md).
"""

import argparse

import rerun.blueprint as rrb
from rerun.datatypes import TimeInt, TimeRangeBoundary


def layout(vehicle: int, at: float | None) -> rrb.Blueprint:
    # With --at every view shows the frame at `at` wherever the time cursor is.
    shown = {}
    if at is not None:
        frame = rrb.VisibleTimeRange(
            "sim_time",
            start=TimeRangeBoundary.absolute(TimeInt(seconds=at)),
            end=TimeRangeBoundary.absolute(TimeInt(seconds=at + 0.49)),
        )
        shown = dict(time_ranges=frame)
    maps = [
        rrb.Spatial2DView(
            origin=f"maps/{vehicle}/{m}", name=f"vehicle {vehicle}: {m}", **shown
        )
        for m in ("forecast", "cost", "entropy")
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="world", name="world", **shown),
            rrb.Vertical(*maps, rrb.TextLogView(origin="events", name="collisions")),
            column_shares=[3, 1],
        ),
        rrb.TimePanel(timeline="sim_time", play_state="paused"),
        collapse_panels=True,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", type=int, required=True, help="the ego whose maps to show")
    p.add_argument("--at", type=float, help="show the frame at this sim_time, seconds")
    p.add_argument("--out", required=True, help="the blueprint file to write (.rbl)")
    a = p.parse_args()
    layout(a.vehicle, a.at).save("mate", a.out)


if __name__ == "__main__":
    main()
