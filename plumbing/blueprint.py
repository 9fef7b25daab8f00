"""The run's layout in Rerun: where each figure goes, and the blueprint that shows it.

Every process logs its scalars through :class:`plumbing.telemetry.Telemetry`,
which puts each figure, by its name, into a *topic*: one entity whose rows
hold several series at once (a ``Scalars`` batch, its series named by a
static ``SeriesLines``). A topic is what one plot shows, so the blueprint
below is fixed and needs no figure names; and one row per topic per call,
instead of one per figure, is what keeps the recordings small
(docs/results.md, "Telemetry").

:data:`ROUTES` maps (process, figure name) to a topic path. ``{entity}`` is
the process' entity (``learner``, ``spectral``, ``actors/<id>``), ``{id}``
its last part. Figures that compare processes (throughput, queues, drops,
lag) go under ``health/<figure>/<id>``, so that one plot gathers every
process without knowing their names: a view's contents can only name a
subtree (``path/**``), not a pattern inside a path. A restarted process
adds ``/restart<n>`` to its topics, so each incarnation keeps its own series.

:func:`layout` is the blueprint every process sends with its recording.
"""

from __future__ import annotations

import re

# (entity pattern, figure-name pattern, topic): the first match wins; both patterns must match whole.
ROUTES: tuple[tuple[str, str, str], ...] = (
    # the learner's evaluations and updates
    ("learner", r"(greedy_)?success_rate", "{entity}/learning/success"),
    ("learner", r"(greedy_)?ratio_to_optimal(_successes)?", "{entity}/learning/steps_per_optimal"),
    ("learner", r"(greedy_)?mean_steps", "{entity}/learning/steps"),
    ("learner", r"mean_return", "{entity}/learning/train_success"),
    ("learner", r"usage\d+", "{entity}/options/usage"),
    ("learner", r"mi|h_o|h_o_given_x|usage_entropy", "{entity}/options/information"),
    ("learner", r"kl_hier|kl_hier_bound", "{entity}/options/kl_bound"),
    ("learner", r"gate\.kl|option\d+\.kl", "{entity}/options/kl"),
    ("learner", r"eigen\d+\.optimal", "{entity}/options/eigenoptions"),
    ("learner", r"eigen\d+\.raises", "{entity}/options/eigen_raises"),
    ("learner", r"batch_staleness", "health/staleness/{id}"),
    ("learner", r"update_s", "health/update_s/{id}"),
    # the spectral worker's exact evaluations and training
    ("spectral", r"(ritz_)?mean_score|(ritz_)?strict_score|whitened_mean_score|subspace_similarity",
     "{entity}/score"),
    ("spectral", r"orthonormality_error|eigenvalue_error", "{entity}/errors"),
    ("spectral", r"(rayleigh|exact)/\d+", "{entity}/rayleigh"),
    ("spectral", r"loss", "{entity}/loss"),
    ("spectral", r"states|edges|evicted_states|evicted_edges", "{entity}/store"),
    ("spectral", r"iterations_per_s", "health/iterations_per_s/{id}"),
    # the actors
    ("actors/.+", r"env_steps_per_s", "health/env_steps_per_s/{id}"),
    ("actors/.+", r"policy_lag_ms", "health/policy_lag_ms/{id}"),
    ("actors/.+", r"policy_version", "{entity}/version"),
    ("router", r"sessions_connected", "health/sessions/{id}"),
    # every process
    (".+", r"queue_depth", "health/queue_depth/{id}"),
    (".+", r"dropped_.+|missing_seq", "health/drops/{id}"),
    (".+", r".+", "{entity}/figures"),
)

# series drawn beside a topic's own, with the same value in every row (the optimum: steps = optimal steps)
CONSTANTS: dict[str, dict[str, float]] = {"learning/steps_per_optimal": {"optimum": 1.0}}

_COMPILED = [(re.compile(e), re.compile(f), t) for e, f, t in ROUTES]


def topic(entity: str, figure: str) -> str:
    """The topic path of ``figure`` logged by the process whose entity is ``entity``."""
    for e, f, template in _COMPILED:
        if e.fullmatch(entity) and f.fullmatch(figure):
            return template.format(entity=entity, id=entity.rsplit("/", 1)[-1])
    raise AssertionError("ROUTES ends with a catch-all")  # pragma: no cover


def constants(path: str) -> dict[str, float]:
    """The constant series a topic carries (:data:`CONSTANTS`, by the end of its path)."""
    return next((c for end, c in CONSTANTS.items() if path == end or path.endswith("/" + end)), {})


# what the blueprint shows, tab by tab: (tab, [(view name, kind, origin)])
TABS: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    ("learning", (
        ("success rate (evaluation)", "series", "learner/learning/success"),
        ("steps / optimal (optimum = 1)", "series", "learner/learning/steps_per_optimal"),
        ("mean steps (evaluation)", "series", "learner/learning/steps"),
        ("success in the training batch", "series", "learner/learning/train_success"),
    )),
    ("options", (
        ("usage per option", "series", "learner/options/usage"),
        ("Î(O; S, A), Ĥ(O), Ĥ(O|X), usage entropy", "series", "learner/options/information"),
        ("hierarchical KL and its bound", "series", "learner/options/kl_bound"),
        ("trust-region KL per step", "series", "learner/options/kl"),
        ("eigenoptions: share of optimal cells", "series", "learner/options/eigenoptions"),
        ("eigenoptions: share of cells whose greedy step raises φ", "series", "learner/options/eigen_raises"),
    )),
    ("spectral", (
        ("score: grouped (mean_score), strict, whitened; ritz_: the published, Ritz-rotated", "series",
         "spectral/score"),
        ("Rayleigh quotients and exact eigenvalues", "series", "spectral/rayleigh"),
        ("errors", "series", "spectral/errors"),
        ("loss", "series", "spectral/loss"),
        ("graph store", "series", "spectral/store"),
    )),
    ("service health", (
        ("env steps/s per actor", "series", "health/env_steps_per_s"),
        ("queue depth", "series", "health/queue_depth"),
        ("drops by reason", "series", "health/drops"),
        ("policy lag: actors, ms from arrival to use", "series", "health/policy_lag_ms"),
        ("policy lag: learner, versions behind", "series", "health/staleness"),
        ("learner update, s", "series", "health/update_s"),
        ("spectral iterations/s", "series", "health/iterations_per_s"),
    )),
    ("images", (
        ("eigenfunctions: exact (top) and learned (bottom)", "image", "spectral/images/eigenfunctions"),
        ("option map: the gate's option per cell, 4 goals", "image", "learner/images/option_map"),
        ("eigenoptions' greedy actions, first goal (up blue, down orange, left green, right red; top of φ white)",
         "image", "learner/images/eigenoptions"),
        ("an evaluation episode", "image", "learner/images/episode"),
    )),
    ("logs", (("events", "text", "/"),)),
    ("other", (
        ("learner", "series", "learner/figures"),
        ("spectral worker", "series", "spectral/figures"),
        ("actors", "series", "actors"),
    )),
)

TIMELINE = "wall"  # the one timeline every process stamps: every tab has data on it


def layout():
    """The blueprint: one tab per group of :data:`TABS`, a grid of views in each."""
    import rerun.blueprint as rrb

    # a plot spans all its data; without this the viewer showed a window around the time cursor
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))
    kinds = {"series": lambda **kw: rrb.TimeSeriesView(axis_x=whole, **kw), "image": rrb.Spatial2DView,
             "text": rrb.TextLogView}
    tabs = [rrb.Grid(*(kinds[kind](name=name, origin=origin) for name, kind, origin in views), name=tab)
            for tab, views in TABS]
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)
