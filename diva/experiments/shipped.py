"""The shipped pipeline in the simulated lab: every choice from the logs alone.

Its models are chosen by :func:`diva.method.selection.select_pipeline` on the naive logs
(go-ahead and speed-mismatch runs): the best candidate of each action set, and the
one the criterion ranks first over both (what ``diva train`` ships). Iterative DiVA
(paper §5) refits the shipped settings on the logs plus the controller's own runs
behind a Braitenberg leader. Nothing here reads a reward, the logs' ground truth or
an evaluation episode: ground truth serves only the evaluation and the Oracles.
"""

from __future__ import annotations

from dataclasses import dataclass

from diva.experiments.policies import PolicySpec
from diva.experiments.recording import record_closed_loop
from diva.method.model import ValueModel
from diva.method.parked import fit_parked, parked_target
from diva.method.selection import PipelineSelection, SelectionGrid, fit_candidate, select_pipeline
from diva.method.settings import holds_stop
from diva.sources.trajectory import Trajectory

ITERATE_SEED = 30_000  # the closed-loop runs of iterative DiVA: seeds 30000, 30001, ...


@dataclass
class ShippedModels:
    """selection: the whole selection; models: the best model of each action set;
    shipped: the action set the criterion ranks first (``diva train``'s model)."""

    selection: PipelineSelection
    models: dict[str, ValueModel]

    @property
    def shipped(self) -> str:
        return self.selection.actions


def select_models(
    trajectories: list[Trajectory], grid: SelectionGrid | None = None, progress=None
) -> ShippedModels:
    """Run the selection over every action set and fit each set's best candidate."""
    grid = grid or SelectionGrid()
    selection = select_pipeline(trajectories, "auto", grid, progress)
    parked = parked_target(trajectories)  # docking logs: the sets with STOP wait only at the goal
    models = {}
    for actions in selection.candidates:
        best = selection.best_of(actions)
        if parked and holds_stop(actions):
            models[actions] = fit_parked(trajectories, best.settings(actions), grid)[0]
        elif actions == selection.actions:
            models[actions] = selection.model
        else:
            models[actions] = fit_candidate(trajectories, best, actions, grid)
    return ShippedModels(selection, models)


def iterate(
    trajectories: list[Trajectory],
    shipped: ShippedModels,
    runs: int,
    steps: int,
    layout: str | None = "lab",
    seed: int = ITERATE_SEED,
) -> tuple[ValueModel, list[Trajectory]]:
    """Iterative DiVA (§5): record ``runs`` closed-loop runs (at most ``steps`` frames, cut
    where the track is lost) of the shipped model behind a Braitenberg leader, add them to
    the logs and refit the shipped settings. Returns the refitted model and the runs."""
    actions = shipped.shipped
    spec = PolicySpec.from_model("DiVA", shipped.models[actions])
    own = [record_closed_loop(spec, seed + k, steps, layout) for k in range(runs)]
    own = [t for t in own if len(t) >= 2]
    model = fit_candidate(trajectories + own, shipped.selection.best, actions, shipped.selection.grid)
    return model, own
