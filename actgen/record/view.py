"""The rerun view of a run: what the viewer service (live) and `actgen replay` (from MCAP) log.

`RunView.add` takes one decoded message and logs it; both paths feed it the same bodies with the
time the viewer or the recorder received them, so a replay shows what the live viewer showed (at
times that differ by what the two took to receive a message). Entity paths:

    /curves/<metric>/<service>/<instance>   every metric of every service (Scalars)
    /episodes/{return,score,length}/<actor> every finished episode
    /frames/<actor>/image, /frames/<actor>/action   an actor's frames, its choice and available set
    /embedding/by_split, /embedding/by_cluster      the actions, projected to 2-D (PCA of the
                                                    training actions), coloured by split / cluster
    /embedding/choices/<actor>              the latest frame's available set, its choice larger
    /embedding/info                         method, model, split sizes, variance explained
    /eval/<split>/{score,ci95}              every evaluation; /eval/final and /eval/summary

Timelines: `wall` (when the message was received), `version` (the weights version a message
belongs to, where it has one) and, on frames, `step` (the actor's step count).
"""

from __future__ import annotations

import colorsys
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from actgen.bus.schemas import SPLITS

SPLIT_CLASSES = ((0, "no split", (128, 128, 128)), (1, "train", (66, 133, 244)), (2, "val", (251, 140, 0)), (3, "test", (52, 168, 83)))
"""Class id (split code + 1), label and colour of each split in the embedding view."""
OUTSIDE_TRAINING = (0, "not in training", (128, 128, 128))
AVAILABLE_COLOUR = (230, 230, 230)
CHOSEN_COLOUR = (229, 57, 53)
POINT_RADIUS = -2.0
"""Negative radii are in screen points, so the points keep their size at any zoom."""
CHOICE_RADIUS = -4.0
CHOSEN_RADIUS = -8.0
NANOSECONDS = 1_000_000_000
EPISODE_BATCH = 4096
"""Episodes of one actor held before they are logged together (one `send_columns` per measure:
logging each alone costs about ten times as much, and episodes are most of a run's messages)."""
EPISODE_MEASURES = ("return", "score", "length")
SHOWN = ("metrics", "episodes", "frames", "embeddings", "eval")
"""The kinds of topic the view shows (see `actgen.record.channels`)."""

CURVE_VIEWS = (
    ("Episode return", ("episode_return",)),
    ("Score", ("score",)),
    ("Losses", ("loss", "policy_loss", "value_loss")),
    ("Entropy", ("entropy",)),
    ("Policy lag (versions)", ("lag_mean", "lag_max")),
    ("Steps/s", ("steps_per_second",)),
)
"""The training curves the blueprint shows, by metric name (every metric is logged)."""


@dataclass(frozen=True)
class Projection:
    """A 2-D linear projection of embeddings: the first two principal axes of the training ones."""

    mean: np.ndarray
    axes: np.ndarray
    """[2, D]; rows past the embedding's rank are zero."""
    explained: np.ndarray
    """Fraction of the training embeddings' variance along each axis."""

    @classmethod
    def fit(cls, vectors: np.ndarray) -> Projection:
        vectors = np.asarray(vectors, dtype=np.float64)
        mean = vectors.mean(axis=0)
        _, singular, right = np.linalg.svd(vectors - mean, full_matrices=False)
        axes = np.zeros((2, vectors.shape[1]))
        explained = np.zeros(2)
        rank = min(2, len(singular))
        axes[:rank] = right[:rank]
        total = float((singular**2).sum())
        if total > 0:
            explained[:rank] = singular[:rank] ** 2 / total
        return cls(mean, axes, explained)

    def __call__(self, vectors: np.ndarray) -> np.ndarray:
        return ((np.asarray(vectors, dtype=np.float64) - self.mean) @ self.axes.T).astype(np.float32)


def cluster_classes(clusters: int) -> list[tuple[int, str, tuple[int, int, int]]]:
    """Class id (cluster + 1), label and colour of each cluster: hues evenly around the wheel."""
    classes = [OUTSIDE_TRAINING]
    for cluster in range(clusters):
        red, green, blue = colorsys.hsv_to_rgb(cluster / max(clusters, 1), 0.75, 0.95)
        classes.append((cluster + 1, f"cluster {cluster}", (round(255 * red), round(255 * green), round(255 * blue))))
    return classes


def blueprint(actors: Sequence[str]) -> rrb.Blueprint:
    """The layout: training curves, each actor's episodes, the embedding space, the evaluation."""
    training = rrb.Grid(*(curve_view(name, metrics) for name, metrics in CURVE_VIEWS), name="Training")
    episodes = rrb.Vertical(
        rrb.Horizontal(*(actor_view(actor) for actor in actors), name="Frames") if actors else rrb.TextLogView(origin="/frames", name="Frames"),
        rrb.Horizontal(*(rrb.TimeSeriesView(origin=f"/episodes/{measure}", name=f"Episode {measure}") for measure in EPISODE_MEASURES)),
        row_shares=[3, 1], name="Episodes",
    )
    embedding = rrb.Horizontal(
        rrb.Spatial2DView(origin="/embedding", contents=["+ /embedding/by_split", "+ /embedding/choices/**"], name="Actions by split"),
        rrb.Spatial2DView(origin="/embedding", contents=["+ /embedding/by_cluster", "+ /embedding/choices/**"], name="Training actions by cluster"),
        rrb.TextDocumentView(origin="/embedding/info", name="Embedding"),
        column_shares=[2, 2, 1], name="Embeddings",
    )
    evaluation = rrb.Horizontal(
        rrb.TimeSeriesView(origin="/eval", contents=[f"+ /eval/{split}/score" for split in SPLITS], name="Score by split"),
        rrb.BarChartView(origin="/eval/final", name="Final score (train, val, test)"),
        rrb.TextDocumentView(origin="/eval/summary", name="Results"),
        name="Evaluation",
    )
    return rrb.Blueprint(rrb.Tabs(training, episodes, embedding, evaluation), rrb.TimePanel(timeline="wall"))


def entity(*parts: str) -> str:
    """An entity path from parts that may hold any character (names come from messages)."""
    return rr.new_entity_path(list(parts))


def curve_view(name: str, metrics: Iterable[str]) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin="/curves", contents=[f"+ /curves/{metric}/**" for metric in metrics], name=name)


def actor_view(actor: str) -> rrb.Vertical:
    """An actor's latest frame, the set it chose from in the embedding space, and its choices."""
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(origin=entity("frames", actor), contents=[f"+ {entity('frames', actor, 'image')}"], name=actor),
            rrb.Spatial2DView(origin="/embedding", contents=["+ /embedding/by_split", f"+ {entity('embedding', 'choices', actor)}"],
                              name=f"{actor}: available set and choice"),
        ),
        rrb.TextLogView(origin=entity("frames", actor, "action"), name=f"{actor}: choices"),
        row_shares=[3, 1],
    )


class RunView:
    """Logs a run's decoded messages to a rerun recording stream."""

    def __init__(self, stream: rr.RecordingStream, frames_per_second: float):
        self.stream = stream
        self.frame_interval_ns = NANOSECONDS / frames_per_second if frames_per_second > 0 else None
        self.projection: Projection | None = None
        self.embeddings: dict[str, Any] | None = None
        self.actors: list[str] = []
        self.named_series: set[str] = set()
        self.final: dict[str, dict[str, Any]] = {}
        self.received: Counter[str] = Counter()
        """Messages given to the view, by kind of topic."""
        self.frames_shown: Counter[str] = Counter()
        """Frames logged, by actor (at most `frames_per_second` of each)."""
        self._last_frame_ns: dict[str, int] = {}
        self._pending_episodes: dict[str, list[tuple]] = {}
        stream.set_log_time_enabled(False)  # the times that matter come with the messages
        stream.set_log_tick_enabled(False)
        stream.log("/embedding/by_split", rr.AnnotationContext(SPLIT_CLASSES), static=True)
        self._send_blueprint()
        self._handlers = dict(zip(SHOWN, (self._metrics, self._episode, self._frame, self._embeddings, self._eval)))

    def shows(self, topic: str) -> bool:
        """Whether messages of `topic` appear in the view (the others need not be decoded)."""
        return topic.split("/", 1)[0] in self._handlers

    def add(self, topic: str, body: dict[str, Any], log_time_ns: int) -> None:
        """Log one message (decoded and validated) received at `log_time_ns` (ns since the epoch);
        messages the view does not show (rollouts, weights, control, liveliness) are ignored.
        Episodes are logged in batches: call `flush` now and then, and at the end."""
        kind = topic.split("/", 1)[0]
        handler = self._handlers.get(kind)
        if handler is not None:
            handler(body, log_time_ns)
            self.received[kind] += 1

    def flush(self) -> None:
        """Log the episodes received since the last flush."""
        for actor, rows in self._pending_episodes.items():
            if rows:
                self._log_episodes(actor, rows)
        self._pending_episodes.clear()

    def _send_blueprint(self) -> None:
        if self.stream.is_enabled():  # rerun refuses a blueprint on a stream turned off by RERUN=off
            self.stream.send_blueprint(blueprint(self.actors))

    def _at(self, log_time_ns: int, version: int | float | None = None) -> None:
        """Log what follows at this time (and weights version, if it has one)."""
        self.stream.reset_time()
        self.stream.set_time("wall", timestamp=np.datetime64(log_time_ns, "ns"))
        if version is not None and version >= 0:
            self.stream.set_time("version", sequence=int(version))

    def _metrics(self, body: dict[str, Any], log_time_ns: int) -> None:
        service, instance = body["service"], body["instance"]
        values = body["values"]
        versioned = {"learner": body["step"], "evaluator": body["step"], "actor": values.get("version")}
        self._at(log_time_ns, versioned.get(service))
        for name, value in values.items():
            path = entity("curves", *name.split("/"), service, instance)
            if path not in self.named_series:
                self.stream.log(path, rr.SeriesLines(names=f"{service}/{instance}"), static=True)
                self.named_series.add(path)
            self.stream.log(path, rr.Scalars(value))

    def _episode(self, body: dict[str, Any], log_time_ns: int) -> None:
        rows = self._pending_episodes.setdefault(body["actor"], [])
        rows.append((log_time_ns, body["version"], body["episode_return"], body["score"], body["length"]))
        if len(rows) >= EPISODE_BATCH:
            self._log_episodes(body["actor"], rows)
            rows.clear()

    def _log_episodes(self, actor: str, rows: list[tuple]) -> None:
        times, versions, *measures = (np.array(column) for column in zip(*rows))
        indexes = [rr.TimeColumn("wall", timestamp=times.astype("datetime64[ns]")), rr.TimeColumn("version", sequence=versions)]
        for measure, values in zip(EPISODE_MEASURES, measures):
            self.stream.send_columns(entity("episodes", measure, actor), indexes=indexes, columns=rr.Scalars.columns(scalars=values))

    def _frame(self, body: dict[str, Any], log_time_ns: int) -> None:
        actor = body["actor"]
        last = self._last_frame_ns.get(actor)
        if self.frame_interval_ns is None or (last is not None and log_time_ns - last < self.frame_interval_ns):
            return
        self._last_frame_ns[actor] = log_time_ns
        self.frames_shown[actor] += 1
        if actor not in self.actors:
            self.actors.append(actor)
            self._send_blueprint()
        self._at(log_time_ns, body["version"])
        self.stream.set_time("step", sequence=body["step"])
        action_set, choice = body["action_set"], body["choice"]
        chosen = int(action_set[choice]) if choice < len(action_set) else None
        self.stream.log(entity("frames", actor, "image"), rr.Image(body["image"]))
        described = f"action {chosen} (#{choice} of {len(action_set)})" if chosen is not None else f"#{choice}, outside the set of {len(action_set)}"
        self.stream.log(entity("frames", actor, "action"), rr.TextLog(
            f"version {body['version']}, step {body['step']}: {described}; available {action_set.tolist()}", level=rr.TextLogLevel.INFO))
        known = self.embeddings is not None and ((action_set >= 0) & (action_set < len(self.embeddings["vectors"]))).all()
        if known:  # frames carry no model id: a set these embeddings do not cover is not drawn
            self._log_choice(actor, action_set, choice)

    def _log_choice(self, actor: str, action_set: np.ndarray, choice: int) -> None:
        positions = self.projection(self.embeddings["vectors"][action_set])
        colours = np.tile(np.array(AVAILABLE_COLOUR, dtype=np.uint8), (len(action_set), 1))
        radii = np.full(len(action_set), CHOICE_RADIUS, dtype=np.float32)
        if choice < len(action_set):
            colours[choice] = CHOSEN_COLOUR
            radii[choice] = CHOSEN_RADIUS
        labels = [str(int(action)) for action in action_set]
        self.stream.log(entity("embedding", "choices", actor), rr.Points2D(positions, colors=colours, radii=radii, labels=labels, show_labels=False))

    def _embeddings(self, body: dict[str, Any], log_time_ns: int) -> None:
        self._at(log_time_ns)
        vectors, split, cluster = body["vectors"], body["split"], body["cluster"]
        in_train = split == 0
        self.embeddings = body
        self.projection = Projection.fit(vectors[in_train] if in_train.sum() >= 2 else vectors)
        positions = self.projection(vectors)
        labels = [str(int(action)) for action in body["ids"]]
        clusters = int(cluster.max()) + 1 if len(cluster) else 0
        self.stream.log("/embedding/by_cluster", rr.AnnotationContext(cluster_classes(clusters)), static=True)
        self.stream.log("/embedding/by_split", rr.Points2D(positions, class_ids=split + 1, radii=POINT_RADIUS, labels=labels, show_labels=False))
        self.stream.log("/embedding/by_cluster", rr.Points2D(positions[in_train], class_ids=cluster[in_train] + 1, radii=POINT_RADIUS,
                                                            labels=[labels[i] for i in np.flatnonzero(in_train)], show_labels=False))
        counts = {name: int((split == code).sum()) for code, name in enumerate(SPLITS)}
        self.stream.log("/embedding/info", rr.TextDocument(
            f"**{body['method']}** embeddings of {len(vectors)} actions ({vectors.shape[1]} dimensions), model `{body['model_id']}`\n\n"
            f"train {counts['train']}, val {counts['val']}, test {counts['test']}, {clusters} clusters\n\n"
            f"the two axes explain {self.projection.explained[0]:.1%} and {self.projection.explained[1]:.1%} "
            "of the training embeddings' variance", media_type=rr.MediaType.MARKDOWN))

    def _eval(self, body: dict[str, Any], log_time_ns: int) -> None:
        self._at(log_time_ns, body["version"])
        split = body["split"]
        self.stream.log(f"/eval/{split}/score", rr.Scalars(body["score"]))
        self.stream.log(f"/eval/{split}/ci95", rr.Scalars(body["ci95"]))
        if body["phase"] != "final":
            return
        self.final[split] = body
        scores = [self.final[name]["score"] if name in self.final else np.nan for name in SPLITS]
        self.stream.log("/eval/final", rr.BarChart(np.array(scores, dtype=np.float64)))
        rows = [f"| {name} | {result['score']:.4f} | ± {result['ci95']:.4f} | {result['episodes']} | {result['version']} |"
                for name, result in ((name, self.final[name]) for name in SPLITS if name in self.final)]
        self.stream.log("/eval/summary", rr.TextDocument(
            f"{body['metric']} of the best validated version\n\n| split | score | 95% | episodes | version |\n|---|---|---|---|---|\n"
            + "\n".join(rows), media_type=rr.MediaType.MARKDOWN))
