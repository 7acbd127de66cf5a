"""The layout a ``.rrd`` file opens on (:func:`blueprint`) and the timeline its views and
entities share (:data:`TIMELINE`); what the recording holds and how it is logged is
:mod:`mexfdi.files.recording`'s."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mexfdi.files.recording import Recording

#: Name of the timeline (a duration in seconds from the start of the run).
TIMELINE = "time"


def blueprint(rec: Recording) -> Any:
    """Each detector's headline (the ratio view, the statistic and threshold, the residuals
    against a band in tabs behind it; the diagnosis lanes below) on top, the telemetry
    below, the 3D attitude and the event log on the right. Every time series view opens on
    the whole run; legends hide on the small panels (telemetry, diagnosis, the many signed
    components) and sit top left elsewhere, over the ratio's fault-free part below 1."""
    import rerun.blueprint as rrb

    t0 = float(rec.time[0]) if len(rec.time) else 0.0
    t1 = float(rec.time[-1]) if len(rec.time) else 1.0
    whole = {
        "time_ranges": rrb.VisibleTimeRange(
            TIMELINE, start=rrb.TimeRangeBoundary.absolute(seconds=t0),
            end=rrb.TimeRangeBoundary.absolute(seconds=t1)),
        "axis_x": rrb.TimeAxis(view_range=rrb.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=t0),
            end=rrb.TimeRangeBoundary.absolute(seconds=t1))),
    }
    corner = rrb.PlotLegend(rrb.components.Corner2D.LeftTop, visible=True)
    hidden = rrb.PlotLegend(visible=False)
    columns = []
    for h, p in zip(rec.headline, rec.residuals, strict=True):
        ratio = rrb.TimeSeriesView(
            origin=f"fdi/{h.detector}/ratio", contents=["$origin/**", "/markers/**"],
            name=f"{h.detector}: {h.setting} statistic / threshold",
            axis_y=rrb.ScalarAxis(range=h.ratio_range()), plot_legend=corner, **whole)
        tabs = [
            ratio,
            rrb.TimeSeriesView(origin=f"fdi/{h.detector}/statistic",
                               name=f"{h.detector}: {h.setting} statistic and threshold",
                               plot_legend=corner, **whole),
            rrb.TimeSeriesView(origin=p.selected.entity,
                               name=f"{p.detector}: selected residuals, {p.setting} band",
                               plot_legend=corner, **whole),
            rrb.TimeSeriesView(origin=p.signed.entity,
                               name=f"{p.detector}: signed components, {p.setting} band",
                               plot_legend=hidden, **whole),
        ]
        col: list[Any] = [rrb.Tabs(*tabs, active_tab=0)]
        if h.diagnosis is not None:
            col.append(rrb.TimeSeriesView(
                origin=f"fdi/{h.detector}/diagnosis",
                name=f"{h.detector}: diagnosis (lane j = {', '.join(h.faults)})",
                plot_legend=hidden, **whole))
        columns.append(rrb.Vertical(*col, row_shares=[3, 1][: len(col)]))
    tel = [rrb.TimeSeriesView(origin=g.entity, name=f"{g.entity.split('/')[-1]} [{g.unit}]",
                              plot_legend=hidden, **whole)
           for g in rec.telemetry]
    # Two columns of views, the first one longer where the count is odd: no empty cell.
    half = -(-len(tel) // 2)
    left = rrb.Vertical(rrb.Horizontal(*columns),
                        rrb.Horizontal(rrb.Vertical(*tel[:half]), rrb.Vertical(*tel[half:])),
                        row_shares=[3, 2])
    log_columns = rrb.TextLogColumns(
        timeline_columns=[rrb.encodings.TimelineColumn(TIMELINE)],
        text_log_columns=[rrb.encodings.TextLogColumn(k)
                          for k in ("LogLevel", "Body")])
    right = rrb.Vertical(
        rrb.Spatial3DView(origin="world", name="attitude (true)"),
        rrb.TextLogView(origin="events", name="FDI events", columns=log_columns),
        row_shares=[1, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 1]),
                         collapse_panels=False)
