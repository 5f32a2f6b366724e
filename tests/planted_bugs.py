"""Plant bugs one at a time and check that the tests catch each (a mutation run, by hand).

    python tests/planted_bugs.py            # every bug below, about 30 min on 2 cores
    python tests/planted_bugs.py 3 5        # only bugs 3 and 5

Each bug is a small edit of one file (the old text must occur exactly once). For each, a
copy of the repository gets the edit and runs the tests named beside it; the bug is caught
when they fail. Subprocesses of the tests see the copy too (PYTHONPATH). Not collected by
pytest: its name does not start with ``test_``. docs/reliability.md lists the results.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (what the bug does, file, old text, new text, the tests that should catch it)
BUGS = [
    (
        "the criterion scores the training runs instead of the held-out ones",
        "diva/method/selection.py",
        "held_runs = np.flatnonzero(fold_of_run == k)",
        "held_runs = np.flatnonzero(fold_of_run != k)",
        "tests/test_selection.py",
    ),
    (
        "the fold fits use 1/C",
        "diva/method/selection.py",
        "estimator.set_params(C=C).fit(X[train], y[train], groups[train])",
        "estimator.set_params(C=1 / C).fit(X[train], y[train], groups[train])",
        "tests/test_selection.py",
    ),
    (
        "held-out runs leak into the fold's training set",
        "diva/method/selection.py",
        "train, held = folds != k, folds == k",
        "train, held = folds >= 0, folds == k",
        "tests/test_selection.py",
    ),
    (
        "wrap and zero-fill swapped in both predict and pull_back",
        "diva/method/transition.py",
        "moved = shift(grid, columns, self.wrap)",
        "moved = shift(grid, columns, not self.wrap)",
        "tests/test_transition.py",
        (
            "return shift(weight_grid, -columns, self.wrap)",
            "return shift(weight_grid, -columns, not self.wrap)",
        ),
    ),
    (
        "DOCK_BEARING in degrees",
        "arena/docking.py",
        "DOCK_BEARING = math.radians(15.0)",
        "DOCK_BEARING = 15.0",
        "tests/test_dock_env.py",
    ),
    (
        "ties go to a turn instead of AHEAD",
        "diva/method/controller.py",
        "if values[best] - ahead > self.margin * abs(ahead - self.model.intercept):",
        "if values[best] - ahead >= self.margin * abs(ahead - self.model.intercept):",
        "tests/test_controller.py",
    ),
    (
        "C ignored when each action set takes its best options",
        "diva/method/selection.py",
        "(c for c in cands if (c.threshold, c.C) == (value.threshold, value.C)), key=lambda c: c.accuracy",
        "(c for c in cands if c.threshold == value.threshold), key=lambda c: c.accuracy",
        "tests/test_selection.py",
    ),
    (
        "the intercept dropped from decide_views' margin",
        "diva/method/controller.py",
        "better = gain > self.margin * np.abs(ahead - self.model.intercept)",
        "better = gain > self.margin * np.abs(ahead)",
        "tests/test_controller.py",
    ),
    (
        "ties between candidates go to the last one",
        "diva/method/selection.py",
        "value = max((c for cands in scored.values() for c in cands), key=lambda c: c.accuracy)",
        "value = max(reversed([c for cands in scored.values() for c in cands]), key=lambda c: c.accuracy)",
        "tests/test_selection.py",
    ),
    (
        "max_range's upper bound raised to 1e9",
        "arena/config.py",
        '_check_range(self, "max_range", 0.0, 20.0, low_open=True)',
        '_check_range(self, "max_range", 0.0, 1e9, low_open=True)',
        "tests/test_arena.py",
    ),
    (
        "each control time gets the latest frame strictly before it",
        "diva/sources/trajectory.py",
        'return times, np.searchsorted(stamps_ns, times, side="right") - 1',
        'return times, np.searchsorted(stamps_ns, times, side="left") - 1',
        "tests/test_sources.py",
    ),
    (
        "the centre crop off by one column",
        "diva/sources/trajectory.py",
        "left = (width - keep) // 2",
        "left = (width - keep) // 2 + 1",
        "tests/test_sources.py",
    ),
    (
        "no decision is ever blind",
        "diva/method/controller.py",
        "return bool(len(values) and (values == values[0]).all())",
        "return False",
        "tests/test_live.py",
    ),
    (
        "one run trains at another threshold than the documented default",
        "diva/method/selection.py",
        'SINGLE_RUN = {"actions": "spin", "threshold": 120, "C": 1e-7}',
        'SINGLE_RUN = {"actions": "spin", "threshold": 100, "C": 1e-7}',
        "tests/test_cli.py tests/test_selection.py",
    ),
    (
        "a PNG header read little-endian",
        "diva/sources/images.py",
        'return struct.unpack(">II", head[16:24])',
        'return struct.unpack("<II", head[16:24])',
        "tests/test_robustness.py",
    ),
    (
        "the node forgets its zero Twist when it stops",
        "diva/robot/ros_node.py",
        "        _stop(publisher, Twist)\n",
        "        pass\n",
        "tests/test_ros.py",
    ),
    (
        "a steps.csv that names a column twice is read (the last wins)",
        "diva/sources/log_folder.py",
        "            if twice:\n",
        "            if False:\n",
        "tests/test_robustness.py",
    ),
    (
        "a video that holds fewer frames than written replaces the old one",
        "diva/sources/video.py",
        "        if written != len(frames):\n",
        "        if False:\n",
        "tests/test_robustness.py",
    ),
    (
        "diva evaluate writes into a folder that holds files",
        "diva/cli/evaluate.py",
        "    if out.exists() and (not out.is_dir() or any(out.iterdir())):\n",
        "    if False:\n",
        "tests/test_robustness.py",
    ),
    (
        "the model's .json copy replaces a file that is not a model's",
        "diva/cli/common.py",
        "        if not ours:\n",
        "        if False:\n",
        "tests/test_robustness.py",
    ),
    (
        "a turn's Twist turns the other way",
        "diva/robot/ros_node.py",
        "return forward * float(self.linear), turn * float(self.angular)",
        "return forward * float(self.linear), -turn * float(self.angular)",
        "tests/test_ros.py",
    ),
    (
        "every arena of a vector env gets the same seed",
        "diva_gym/vector_env.py",
        "return [int(seed) + i for i in range(n)]",
        "return [int(seed) for i in range(n)]",
        "tests/test_vector_env.py",
    ),
    (
        "the vector env's reset step keeps the last reward",
        "diva_gym/vector_env.py",
        "self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False",
        "self._terminations[i], self._truncations[i] = False, False",
        "tests/test_vector_env.py",
    ),
    (
        "the vector env's time limit is one step late",
        "diva_gym/vector_env.py",
        "self._elapsed[i] >= self.max_episode_steps",
        "self._elapsed[i] > self.max_episode_steps",
        "tests/test_vector_env.py",
    ),
    (
        "the SB3 adapter calls a time limit a termination",
        "diva_gym/sb3.py",
        'last["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])',
        'last["TimeLimit.truncated"] = False',
        "tests/test_vector_env.py",
    ),
    (
        "the detector threads' blocks come back in the wrong order",
        "diva/method/features.py",
        "return [found for block in pool.map(detect_block, blocks) for found in block]",
        "return [found for block in list(pool.map(detect_block, blocks))[::-1] for found in block]",
        "tests/test_features.py",
    ),
    (
        "states of equal y are ranked as pairs in the O(n log n) sums",
        "diva/method/pair_sums.py",
        """        while a < m:  # upward in y: the tree holds the states of lower y
            b = a
            while b < m and y[members[b]] == y[members[a]]:
                b += 1""",
        """        while a < m:  # upward in y: the tree holds the states of lower y
            b = a + 1""",
        "tests/test_ranking.py",
    ),
    (
        "the less preferred state's margin takes the wrong sign",
        "diva/method/pair_sums.py",
        "_prefix(count, q) * (1.0 + s_j)",
        "_prefix(count, q) * (1.0 - s_j)",
        "tests/test_ranking.py",
    ),
    (
        "the paper's actions are fitted with no scale search when the search was left open",
        "diva/method/pipeline.py",
        "if not holds_stop(self.actions) and self.scale_search is None:",
        "if False:",
        "tests/test_pipeline.py",
    ),
    (
        "one run ignores the C a user gave and takes the single-run default",
        "diva/method/selection.py",
        'SINGLE_RUN["C"] if C is None else C,',
        'SINGLE_RUN["C"],',
        "tests/test_pipeline.py",
    ),
    (
        "the keypoint table keeps only the scores above a threshold, not those at it",
        "diva/method/features.py",
        "keep = self.scores >= threshold",
        "keep = self.scores > threshold",
        "tests/test_features.py",
    ),
    (
        "Kendall's tau counts no pair tied in x",
        "diva/method/pair_sums.py",
        "            x_ties += dx == 0",
        "            x_ties += 0",
        "tests/test_ranking.py",
    ),
    (
        "lookahead values the further actions at the first step's view",
        "diva/method/controller.py",
        "searched = [transition.pull_back(w, a, block) for w in searched for a in self.actions]",
        "searched = [w for w in searched for a in self.actions]",
        "tests/test_controller.py",
    ),
    (
        "the criterion's class accuracies are given to the wrong classes",
        "diva/method/selection.py",
        "np.repeat(np.arange(len(sizes)), sizes)",
        "np.repeat(np.arange(len(sizes))[::-1], sizes)",
        "tests/test_selection.py",
    ),
    (
        "the vector env resizes its frames bilinearly, not by area as ResizeObservation",
        "diva_gym/vector_env.py",
        "interpolation=cv2.INTER_AREA",
        "interpolation=cv2.INTER_LINEAR",
        "tests/test_vector_env.py",
    ),
    (
        "diva run --lookahead never reaches the episodes' controller",
        "diva/experiments/policies.py",
        'given = (("mode", mode), ("margin", margin), ("lookahead", lookahead))',
        'given = (("mode", mode), ("margin", margin))',
        "tests/test_cli.py",
    ),
    (
        "sparse views are decided in reverse order",
        "diva/method/controller.py",
        "                grids\n                if grids.format",
        "                grids[::-1]\n                if grids.format",
        "tests/test_controller.py",
    ),
    (
        "a spin predicted with the looming of a forward step",
        "diva/method/transition.py",
        "looms = action == Action.AHEAD or (self.turn_scale and action in FORWARD_ACTIONS)",
        "looms = action in (Action.AHEAD, Action.SPIN_RIGHT, Action.SPIN_LEFT) or (\n"
        "            self.turn_scale and action in FORWARD_ACTIONS\n        )",
        "tests/test_transition.py tests/test_controller.py",
    ),
    (
        "the spin set's Oracle spins away from the leader",
        "diva/experiments/policies.py",
        "return Action.SPIN_LEFT if action == Action.LEFT else Action.SPIN_RIGHT",
        "return Action.SPIN_RIGHT if action == Action.LEFT else Action.SPIN_LEFT",
        "tests/test_experiments.py",
    ),
    (
        "the criterion does not count a spin toward the leader as undoing a sideways view",
        "diva/method/selection.py",
        "left, right = (Action.LEFT, Action.SPIN_LEFT), (Action.RIGHT, Action.SPIN_RIGHT)",
        "left, right = (Action.LEFT,), (Action.RIGHT,)",
        "tests/test_selection.py",
    ),
    (
        "the arena's spins drive forward at half speed",
        "arena/sim.py",
        "int(a): (linear * speed - angular * turn, linear * speed + angular * turn)",
        "int(a): ((linear or 0.5) * speed - angular * turn, (linear or 0.5) * speed + angular * turn)",
        "tests/test_arena.py",
    ),
    (
        "the controller keeps one future per action where it should drop only duplicates",
        "diva/method/controller.py",
        "distinct.append(list(kept.values()))",
        "distinct.append(list(kept.values())[:1])",
        "tests/test_controller.py",
    ),
    (
        "diva replay counts a spin as the opposite turn",
        "diva/cli/replay.py",
        "Action.SPIN_RIGHT: Action.RIGHT, Action.SPIN_LEFT: Action.LEFT}",
        "Action.SPIN_RIGHT: Action.LEFT, Action.SPIN_LEFT: Action.RIGHT}",
        "tests/test_cli.py -k spin_as_its_turn",
    ),
    (
        "diva sim-ros's robot keeps the speed set, so a spin arrives as an arc",
        "diva/cli/ros.py",
        'default="spin",',
        'default="speed",',
        "tests/test_cli.py -k default_sim_robot",
    ),
    (
        "RankSVM's tied blocks ignore the group, so equal y in two runs counts as a tie",
        "diva/method/ranking.py",
        "(sorted_group[1:] != sorted_group[:-1]) | (sorted_y[1:] != sorted_y[:-1])",
        "(sorted_y[1:] != sorted_y[:-1])",
        "tests/test_ranking.py -k pair_count",
    ),
    (
        "the docking benchmark's margin rows, set by evaluation, are not marked so",
        "benchmarks/docking.py",
        '"set_by_evaluation": by_evaluation,',
        '"set_by_evaluation": False,',
        "tests/test_benchmarks.py -k docking_quick",
    ),
    (
        "docking_stall records the value before the step AHEAD as the value after it",
        "benchmarks/docking_stall.py",
        '"value_after_ahead": float(model.values(after[None, :, :, 0])[0]),',
        '"value_after_ahead": float(model.values(frame[None])[0]),',
        "tests/test_benchmarks.py -k docking_stall",
    ),
    (
        "the docs' note of diva train's time swaps the fastest and the slowest run",
        "docs/generate.py",
        "({min(c['wall_s_all']):.1f} to {max(c['wall_s_all']):.1f} s)",
        "({max(c['wall_s_all']):.1f} to {min(c['wall_s_all']):.1f} s)",
        "tests/test_docs.py -k train_speed_note",
    ),
    (
        "train_speed's whole-command CPU seconds read the command's own process, not its child",
        "benchmarks/train_speed.py",
        "before = resource.getrusage(resource.RUSAGE_CHILDREN)",
        "before = resource.getrusage(resource.RUSAGE_SELF)",
        "tests/test_benchmarks.py -k train_speed",
        (
            "after = resource.getrusage(resource.RUSAGE_CHILDREN)",
            "after = resource.getrusage(resource.RUSAGE_SELF)",
        ),
    ),
    (
        "env_speed prints the workers row's baseline as its own rate",
        "benchmarks/env_speed.py",
        'f"native vector env x8, workers={WORKERS}: {shared[0]:.0f} env steps/s, "',
        'f"native vector env x8, workers={WORKERS}: {shared[1]:.0f} env steps/s, "',
        "tests/test_benchmarks.py -k env_speed",
    ),
    (
        "failure_modes counts the model's action as the Oracle's and the Oracle's as the model's",
        "benchmarks/failure_modes.py",
        "out[band][index[wanted], index[chosen]] += 1",
        "out[band][index[chosen], index[wanted]] += 1",
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "failure_modes counts only AHEAD as not turning (STOP is not turning either)",
        "benchmarks/failure_modes.py",
        "kept = sum(c in (Action.AHEAD, Action.STOP) for _, _, c in rows)",
        "kept = sum(c == Action.AHEAD for _, _, c in rows)",
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "failure_modes puts the leader at the Oracle's stop distance in the near band",
        "benchmarks/failure_modes.py",
        "if distance_m < ORACLE_STOP_DISTANCE:",
        "if distance_m <= ORACLE_STOP_DISTANCE:",
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "failure_modes' decision map turns the follower the other way from what it reports",
        "benchmarks/failure_modes.py",
        "arena.place(np.array([x, y, heading + offset]), np.array([*leader_xy, heading]))",
        "arena.place(np.array([x, y, heading - offset]), np.array([*leader_xy, heading]))",
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "a moving target zooms every view by scale once more instead of dividing it out",
        "diva/method/transition.py",
        'return own / float(self.scale) if self.target == "moving" else own',
        'return own * float(self.scale) if self.target == "moving" else own',
        "tests/test_transition.py tests/test_controller.py",
    ),
    (
        "the criterion scores the candidates with the fitted model's moving target",
        "diva/method/selection.py",
        'controller = controller_settings(name, wrap, scales, grid, target="static")',
        "controller = controller_settings(name, wrap, scales, grid)",
        "tests/test_selection.py",
    ),
    (
        "a moving target is not saved with the model",
        "diva/method/transition.py",
        'return out if self.target == "static" else {**out, "target": self.target}',
        "return out",
        "tests/test_transition.py",
    ),
    (
        "failure_modes records the leader's bearing as its distance",
        "benchmarks/failure_modes.py",
        'float(info["leader_distance"])',
        'float(info["leader_bearing"])',
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "target_study's paired difference is static less moving",
        "benchmarks/target_study.py",
        "diff = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)",
        "diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)",
        "tests/test_benchmarks.py -k target_study_pairs",
    ),
    (
        "docking.py --no-sb3 keeps the DiVA rows of the file it replaces instead of its SB3 rows",
        "benchmarks/docking.py",
        'sb3 = [r for r in earlier["rows"] if r["seed"] is not None]',
        'sb3 = [r for r in earlier["rows"] if r["seed"] is None]',
        "tests/test_benchmarks.py -k docking_quick",
    ),
    (
        "the failure-modes table reads the first disagreement of a set that has none",
        "docs/generate.py",
        'top = s["top_disagreements"][0] if s["top_disagreements"] else None',
        'top = s["top_disagreements"][0]',
        "tests/test_docs.py -k failure_modes",
    ),
    (
        "a worker's infos keep the worker's own arena numbers",
        "diva_gym/vector_workers.py",
        "(share.start + i, info)\n",
        "(i, info)\n",
        "tests/test_vector_env.py -k four_vector_episodes",
    ),
    (
        "the workers get the actions of the share before theirs",
        "diva_gym/vector_workers.py",
        "[actions[s] for s in self.shares[1:]]",
        "[actions[s] for s in self.shares[:-1]]",
        "tests/test_vector_env.py -k four_vector_episodes",
    ),
    (
        "a worker's errors number its arenas from 0",
        "diva_gym/vector_workers.py",
        "reshape(shape)[share], share.start)",
        "reshape(shape)[share], 0)",
        "tests/test_vector_env.py -k disabled_autoreset",
    ),
    (
        "the SB3 adapter's set_attr reaches every arena",
        "diva_gym/sb3.py",
        'self.venv.call_at(sorted(set(self._get_indices(indices))), "__setattr__", attr_name, value)',
        'self.venv.call_at(range(self.num_envs), "__setattr__", attr_name, value)',
        "tests/test_vector_env.py -k sb3_adapter",
    ),
    (
        "a long message is announced after the pipe is written",
        "diva_gym/vector_workers.py",
        """            control[1] = -1
            control[0] += 1
            self._ready.release()
            self._writer.send_bytes(payload)""",
        """            control[1] = -1
            self._writer.send_bytes(payload)
            control[0] += 1
            self._ready.release()""",
        "tests/test_vector_env.py -k longer_than_the_channel",
    ),
    (
        "the thresholds scored in processes come back in reverse order",
        "diva/method/selection.py",
        "yield from pool.map(_forked_task, items)",
        "yield from reversed(list(pool.map(_forked_task, items)))",
        "tests/test_selection.py -k processes",
    ),
    (
        "the workers' pictures come before the vector env's own",
        "diva_gym/vector_workers.py",
        "return tuple(picture for part in answers for picture in part)",
        "return tuple(picture for part in answers[1:] + answers[:1] for picture in part)",
        "tests/test_vector_env.py -k pictures",
    ),
    (
        "a vector env collected without close() leaves its workers running",
        "diva_gym/vector_env.py",
        """        if not getattr(self, "closed", True) and getattr(self, "_shards", None) is not None:
            self.close()""",
        """        pass""",
        "tests/test_vector_env.py -k pictures",
    ),
    (
        "a request left unanswered by an interrupt is not waited for before the next",
        "diva_gym/vector_workers.py",
        "            if earlier is not None:",
        "            if False:",
        "tests/test_vector_env.py -k interrupt",
    ),
    (
        "the SB3 adapter's get_attr calls a method instead of returning it",
        "diva_gym/sb3.py",
        'self.venv.call_at(arenas, "__getattribute__", attr_name)',
        "self.venv.call_at(arenas, attr_name)",
        "tests/test_vector_env.py -k sb3_adapter",
    ),
    (
        "a worker builds its arenas without the env's arguments",
        "diva_gym/vector_workers.py",
        "venv = vector_class(share.stop - share.start, workers=0, copy=False, **env_kwargs)",
        "venv = vector_class(share.stop - share.start, workers=0, copy=False)",
        "tests/test_vector_env.py -k spawn",
    ),
    (
        "diva train counts the machine's cores, not the ones it may use",
        "diva/cli/common.py",
        "return max(len(os.sched_getaffinity(0)), 1)",
        "return os.cpu_count() or 1",
        "tests/test_cli.py -k cores",
    ),
    (
        "a segment query with no hit reports the last hit's distance",
        "arena/chipmunk.py",
        "return None if shape == ffi.NULL else info.alpha",
        "return info.alpha",
        "tests/test_chipmunk.py -k segment_queries",
    ),
    (
        "the blur rounds half to even instead of half up",
        "arena/imaging.py",
        "out[r] = np.uint8(min(np.floor((total + _HALF) * _SCALE), np.float32(255.0)))",
        "out[r] = np.uint8(min(np.rint(total * _SCALE), np.float32(255.0)))",
        "tests/test_imaging.py",
    ),
    (
        "the robots drive without the left wheel's slip",
        "arena/robot.py",
        "left = float(left * (1.0 - self.calibration / 2) * (1.0 + slip[0]))",
        "left = float(left * (1.0 - self.calibration / 2))",
        "tests/test_chipmunk.py -k recorded",
    ),
    (
        "the start placement consumes one draw too few",
        "arena/sim.py",
        "chosen, made = (x, y, heading), i + 1",
        "chosen, made = (x, y, heading), i",
        "tests/test_chipmunk.py -k recorded",
    ),
    (
        "the arenas of a named layout share one camera's buffers, not only its tables",
        "arena/camera.py",
        "        twin._init_billboards()\n",
        "",
        "tests/test_arena.py -k share_one_atlas",
    ),
    (
        "a named layout's camera is shared whatever the camera's configuration",
        "arena/sim.py",
        "self.config.layout, self.config.camera, self.config.robot",
        "self.config.layout, CameraConfig(), self.config.robot",
        "tests/test_arena.py -k share_one_atlas",
    ),
    (
        "twin cameras render into one frame buffer",
        "arena/camera.py",
        "        twin._columns = np.empty_like(self._columns)\n",
        "",
        "tests/test_arena.py -k twin_cameras",
    ),
    (
        "a worker's error reaches the vector env without the worker's traceback",
        "diva_gym/vector_workers.py",
        'answer = encode(number, "error", with_worker_traceback(error))',
        'answer = encode(number, "error", error)',
        "tests/test_vector_env.py -k error_in_one_worker",
    ),
    (
        "pymunk's API as the fallback reads a body's angle with the wrong sign",
        "arena/chipmunk.py",
        "    return x, y, body.angle\n",
        "    return x, y, -body.angle\n",
        "tests/test_chipmunk.py -k through_pymunks_api",
    ),
    (
        "step_breakdown counts one reset too many",
        "benchmarks/step_breakdown.py",
        "    step = (time.perf_counter() - start) / len(actions)\n",
        "    step = (time.perf_counter() - start) / len(actions)\n    resets += 1\n",
        "tests/test_benchmarks.py -k step_breakdown",
    ),
    (
        "a restarted robot keeps its old joints and their accumulated impulses",
        "arena/robot.py",
        "*self._new_joints())\n        put_back(space, self.parts)\n",
        "*self.parts[3:])\n        put_back(space, self.parts)\n",
        "tests/test_arena.py -k restarted",
    ),
    (
        "a restarted robot keeps the bias velocity the contact solver left on it",
        "arena/robot.py",
        "            pymunk.Body.update_position(body, 0.0)\n",
        "            pass\n",
        "tests/test_arena.py -k restarted",
    ),
    (
        "the substeps steer the control body along its own heading, not the robot's",
        "arena/chipmunk.py",
        "            angle = get_angle(body._body)\n",
        "            angle = get_angle(control._body)\n",
        "tests/test_chipmunk.py -k recorded",
    ),
    (
        "is_free's direct query takes a shape at exactly the radius as touching",
        "arena/chipmunk.py",
        "lib.cpSpacePointQueryNearest(self._space, point, distance, shape_filter, ffi.NULL)",
        "lib.cpSpacePointQueryNearest(self._space, point, distance * (1 + 2**-40), shape_filter, ffi.NULL)",
        "tests/test_chipmunk.py -k point_queries",
    ),
    (
        "the start search's wall test drops poses whose runway ends near a wall",
        "arena/sim.py",
        "return (gap_x >= length * np.abs(c)) & (gap_y >= length * np.abs(s))",
        "return (gap_x >= (length + 1.0) * np.abs(c)) & (gap_y >= (length + 1.0) * np.abs(s))",
        "tests/test_arena.py -k start_pose",
    ),
    (
        "pymunk's step is skipped after shapes were removed",
        "arena/chipmunk.py",
        "        or space._removed_shapes\n",
        "",
        "tests/test_chipmunk.py -k bookkeeping",
    ),
    (
        "restart takes the old joints out of Chipmunk's space but not out of pymunk's books",
        "arena/chipmunk.py",
        "        else:\n            space.remove(thing)\n",
        "        else:\n            lib.cpSpaceRemoveConstraint(space._space, thing._constraint)\n",
        "tests/test_arena.py -k books",
    ),
    (
        "the kernels' cache is stamped with each kernel's own file only, as numba's is",
        "arena/jit.py",
        "            return self._inner.get_source_stamp(), kernel_sources_digest()\n",
        "            return self._inner.get_source_stamp()\n",
        "tests/test_raycast.py -k inlines",
    ),
    (
        "the substeps after the first are Chipmunk's bare steps even with collision handlers",
        "arena/world.py",
        "        locked = has_collision_handlers(self.space)  # their callbacks need pymunk's lock\n",
        "        locked = False\n",
        "tests/test_arena.py -k lock",
    ),
    (
        "an interrupted restart is resumed by the next reset",
        "arena/world.py",
        "self._restarting = True  # until the parts are back: an interrupted restart is not resumed\n",
        "",
        "tests/test_arena.py -k interrupted",
    ),
    (
        "place_body sets the position before the angle, through a diverged body's NaN rotation",
        "arena/chipmunk.py",
        "        lib.cpBodySetAngle(body._body, angle)\n        lib.cpBodySetPosition(body._body, (x, y))\n",
        "        lib.cpBodySetPosition(body._body, (x, y))\n        lib.cpBodySetAngle(body._body, angle)\n",
        "tests/test_chipmunk.py -k diverged",
    ),
    (
        "diva train warns of a late value peak whatever the actions, STOP or not",
        "diva/method/pipeline.py",
        "if not holds_stop(self.settings.actions) or 2 * len(late) <= len(self.peak_frames):",
        "if 2 * len(late) <= len(self.peak_frames):",
        "tests/test_pipeline.py -k peak",
    ),
    (
        "the value's peak along a run is read one frame off",
        "diva/method/selection.py",
        "int(np.argmax(values[end - n : end]))",
        "int(np.argmax(values[end - n : end])) + 1",
        "tests/test_pipeline.py -k peak",
    ),
    (
        "the vector env takes no time limit for max_episode_steps=None",
        "diva_gym/vector_env.py",
        "max_episode_steps = registered_time_limit(self.env_id)",
        "max_episode_steps = None",
        "tests/test_vector_env.py -k registered_one",
    ),
    (
        "the SB3 adapter accepts a vector env that returns its own buffer",
        "diva_gym/sb3.py",
        "if not venv.copy:",
        "if False:",
        "tests/test_vector_env.py -k own_buffer",
    ),
    (
        "call('reset') leaves the arena's time limit running",
        "diva_gym/vector_env.py",
        'if name == "reset":  # as in SyncVectorEnv',
        'if name == "never":  # as in SyncVectorEnv',
        "tests/test_vector_env.py -k restarts_the_time_limit",
    ),
    (
        "a request that cannot be pickled is sent as a command named 'error'",
        "diva_gym/vector_workers.py",
        "messages = [encode_request(self._number, command, payload) for payload in payloads]",
        "messages = [encode(self._number, command, payload) for payload in payloads]",
        "tests/test_vector_env.py -k cannot_be_sent_changes",
    ),
    (
        "a closed vector env steps on",
        "diva_gym/vector_env.py",
        "        if self.closed:",
        "        if False:",
        "tests/test_vector_env.py -k closed_vector",
    ),
    (
        "a source inside another given source is read twice",
        "diva/cli/common.py",
        "if where == earlier or earlier in where.parents or where in earlier.parents:",
        "if where == earlier:",
        "tests/test_robustness.py -k given_twice",
    ),
    (
        "a failed evaluate leaves its empty folders",
        "diva/cli/evaluate.py",
        "remove_empty_folders(out, keep_top=existed)",
        "None",
        "tests/test_robustness.py -k block_its_rerun",
    ),
    (
        "a log's actions are not range-checked with their row",
        "diva/sources/trajectory.py",
        '"action": lambda v: np.isin(v, codes),',
        '"action": lambda v: v == v,',
        "tests/test_logs.py -k range_checked",
    ),
    (
        "a frame is padded to 4:3 whatever the size",
        "diva/sources/trajectory.py",
        'if fit == "pad" and padded > MAX_FRAME_PIXELS:',
        "if False:",
        "tests/test_robustness.py -k padding_a_strip",
    ),
    (
        "a folder of runs with a folder that is no run is read as one run",
        "diva/sources/read.py",
        "    if any(is_run.values()):",
        "    if False:",
        "tests/test_sources.py -k folder_of_bags",
    ),
    (
        "outputs keep mkdtemp's and mkstemp's private modes",
        "diva/fileio.py",
        "os.chmod(path, (0o777 if folder else 0o666) & ~mask)",
        "os.chmod(path, (0o700 if folder else 0o600) & ~mask)",
        "tests/test_robustness.py -k as_readable",
    ),
    (
        "an image folder's times read '1_0' as 10",
        "diva/sources/trajectory.py",
        'if "_" in text or text != text.strip():',
        "if text != text.strip():",
        "tests/test_robustness.py -k csv_writes",
    ),
    (
        "diva export writes a video at --rate, not its frames' rate",
        "diva/cli/export.py",
        "fps = frame_rate(trajs[0].times, args.rate)",
        "fps = args.rate",
        "tests/test_robustness.py -k dataset_id_first",
    ),
    (
        "FFmpeg's own log lines reach standard error",
        "diva/sources/video.py",
        'os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")',
        "pass",
        "tests/test_robustness.py -k log_lines",
    ),
    (
        "failure_modes counts a turn the same way as a turn the other way",
        "benchmarks/failure_modes.py",
        "TURN_SIDE.get(Action(c), 0) == -TURN_SIDE[Action(w)]",
        "TURN_SIDE.get(Action(c), 0) == TURN_SIDE[Action(w)]",
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "failure_modes reports the last episode's last sighting for every lost episode",
        "benchmarks/failure_modes.py",
        "lost_at = [d for _, was_lost, _, d in ends if was_lost and d is not None]",
        "lost_at = [ends[-1][3] for _, was_lost, _, d in ends if was_lost and d is not None]",
        "tests/test_benchmarks.py -k failure_modes",
    ),
    (
        "a ROS bag's restarted clock starts the new run one message early",
        "diva/sources/ros_bags.py",
        "for i in (np.flatnonzero(np.diff(stamps_ns) < -gap_ns) + 1).tolist():",
        "for i in np.flatnonzero(np.diff(stamps_ns) < -gap_ns).tolist():",
        "tests/test_sources.py -k clock_that_starts_again",
    ),
    (
        "diva sim-ros starts its clock again each episode",
        "diva/robot/sim_ros.py",
        "self.start = self.at(steps) + EPISODE_PAUSE_S",
        "self.start = EPISODE_PAUSE_S",
        "tests/test_sources.py -k sim_ros_reads_back",
    ),
    (
        "an image folder warns of one image a step when it has its times, not when it lacks them",
        "diva/sources/images.py",
        "if fps is None and not (path / TIMES_FILE).is_file():",
        "if fps is None and (path / TIMES_FILE).is_file():",
        "tests/test_sources.py -k image_folder_without_times",
    ),
    (
        "provenance marks a run -dirty for another benchmark's report",
        "diva/experiments/provenance.py",
        'dirty = _changed(root, ".", *(f":!{path}" for path in NOT_CODE))',
        'dirty = _changed(root, ".")',
        "tests/test_benchmarks.py -k provenance_marks",
    ),
    (
        "env_speed's quartiles are the 10th and 90th percentiles",
        "benchmarks/env_speed.py",
        "np.quantile(rate[3], [0.25, 0.75])",
        "np.quantile(rate[3], [0.1, 0.9])",
        "tests/test_benchmarks.py -k env_speed_keeps",
    ),
    (
        "a vector env's arenas carry the registered time limit, not the one given",
        "diva_gym/vector_env.py",
        "dataclasses.replace(registered, kwargs=kwargs, max_episode_steps=max_episode_steps)",
        "dataclasses.replace(registered, kwargs=kwargs)",
        "tests/test_vector_env.py -k spec_gymnasium_make",
    ),
    (
        "the failure_modes table lists only the bands with a value gap",
        "docs/generate.py",
        '"-" if gap_of.get(b) is None else f"{gap_of[b]:.4f}" for b in ("near", "mid", "far")',
        'f"{gap_of[b]:.4f}" for b in ("near", "mid", "far") if gap_of.get(b) is not None',
        "tests/test_docs.py -k failure_modes",
    ),
    (
        "the vector env's render() without a render_mode returns None without a word",
        "diva_gym/vector_env.py",
        "gym.logger.warn(\n"
        '                "render() called without a render_mode; pass render_mode= to gymnasium.make_vec", '
        "stacklevel=2\n            )",
        "pass",
        "tests/test_vector_env.py -k render_without_a_render_mode",
    ),
    (
        "one message received late is read as a restart of the camera's clock",
        "diva/sources/ros_bags.py",
        "if i + 1 == n or stamps_ns[i + 1] < latest - gap_ns:",
        "if True:",
        "tests/test_sources.py -k received_late",
    ),
    (
        "docking --no-sb3 keeps the rows of an edited report without a word",
        "diva/experiments/provenance.py",
        "        return _changed(path.parent, path.name)",
        "        return False",
        "tests/test_benchmarks.py -k report_read",
    ),
    (
        "a file named f%d.png is opened as the image sequence f0.png, f1.png, ... beside it",
        "diva/sources/video.py",
        "    if match:\n",
        "    if False:\n",
        "tests/test_sources.py tests/test_live.py -k image_sequence",
    ),
    (
        "the training set stacks the runs' features in reverse order",
        "diva/method/training_data.py",
        "features.transform(traj.frames) for traj in trajectories]",
        "features.transform(traj.frames) for traj in trajectories[::-1]]",
        "tests/test_logs.py -k training_set",
    ),
    (
        "the far views' keypoints are centred two pixels off",
        "diva/method/features.py",
        "offset = np.array([(width - size[0]) / 2, (height - size[1]) / 2])",
        "offset = np.array([(width - size[0]) / 2 + 2, (height - size[1]) / 2])",
        "tests/test_features.py -k farther",
    ),
    (
        "the bootstrap interval takes the 5th and 95th percentiles for a 95 % level",
        "diva/experiments/evaluation.py",
        "np.quantile(stats, [(1 - level) / 2, 1 - (1 - level) / 2])",
        "np.quantile(stats, [(1 - level), level])",
        "tests/test_experiments.py -k bootstrap_and",
    ),
    (
        "contact.py's Oracle row lets the model decide while the leader is out of sight",
        "benchmarks/contact.py",
        'if handover_m == ORACLE_ALONE or (info["visible"] and info["leader_distance"] < handover_m):',
        'if info["visible"] and info["leader_distance"] < handover_m:',
        "tests/test_benchmarks.py -k hand_over",
    ),
    (
        "diva train --out replaces an existing .npz that is not a model",
        "diva/cli/common.py",
        "    if npz.exists():\n        from diva.method.model_file import ModelFileError",
        "    if False:\n        from diva.method.model_file import ModelFileError",
        "tests/test_robustness.py -k never_replaces",
    ),
    (
        "a control rate has no lower bound (1e-12 Hz overflows the period)",
        "diva/sources/trajectory.py",
        "math.isfinite(rate) and MIN_RATE_HZ <= rate <= MAX_RATE_HZ",
        "math.isfinite(rate) and 0 < rate <= MAX_RATE_HZ",
        "tests/test_robustness.py -k rates_and_lesions",
    ),
    (
        "an image folder decodes every image, not the ones its control steps take",
        "diva/sources/images.py",
        "kept = sorted(set(picks.tolist()))",
        "kept = list(range(len(images)))",
        "tests/test_sources.py -k decodes_only",
    ),
    (
        "a ROS bag damaged after it opens reaches the user as the reader's own error",
        "diva/sources/ros_bags.py",
        "    except Exception as exc:  # rosbags' ReaderError, a bare AssertionError, struct errors",
        "    except LogError as exc:  # rosbags' ReaderError, a bare AssertionError, struct errors",
        "tests/test_sources.py -k damaged_ros1",
    ),
    (
        "a JPEG's size is looked for in its first 64 KiB only",
        "diva/sources/images.py",
        "size = _jpeg_size(memoryview(np.ascontiguousarray(data))) if jpeg else",
        "size = _jpeg_size(data[:65536].tobytes()) if jpeg else",
        "tests/test_robustness.py -k jpeg_size",
    ),
    (
        "a video's frame size is not bounded before decoding",
        "diva/sources/video.py",
        "    if width * height > MAX_FRAME_PIXELS:",
        "    if False:",
        "tests/test_robustness.py -k huge_frames",
    ),
    (
        "a Minari dataset's declared image shapes are not bounded before reading",
        "diva/sources/minari_datasets.py",
        '    check_observation_sizes(data / "main_data.hdf5", path)\n',
        "",
        "tests/test_sources.py -k huge_images",
    ),
    (
        "outputs are checked with os.access, which says yes to root on /sys",
        "diva/cli/common.py",
        "if not (folder.is_dir() and _can_create_in(folder)):",
        "if not (folder.is_dir() and os.access(folder, os.W_OK)):",
        "tests/test_robustness.py -k refuses_files",
    ),
    (
        "a log's seed is not bounded to int64",
        "diva/sources/log_folder.py",
        "type(seed) is int and 0 <= seed < 2**63",
        "type(seed) is int and 0 <= seed",
        "tests/test_robustness.py -k meta_fields",
    ),
    (
        "a deleted frame is blamed on steps.csv's row count",
        "diva/sources/log_folder.py",
        "    _check_numbered(frames_dir, pngs)\n",
        "",
        "tests/test_robustness.py -k named_for_what",
    ),
    (
        "a failed close of steps.csv in abort() hides the error that brought it there",
        "diva/sources/log_folder.py",
        "        with contextlib.suppress(OSError):\n            self._steps.close()\n",
        "        self._steps.close()\n",
        "tests/test_logs.py -k full_disk",
    ),
    (
        "a failed atomic write names its temporary file",
        "diva/fileio.py",
        "    return OSError(exc.errno, exc.strerror, str(path))",
        "    return exc",
        "tests/test_logs.py -k atomic_write_names",
    ),
    (
        "an image cut short is left to its decoder",
        "diva/sources/images.py",
        "    _check_complete(data, jpeg, where)\n",
        "",
        "tests/test_robustness.py -k cut_short",
    ),
    (
        "a JPEG a camera padded with zeros is taken as cut short",
        "diva/sources/images.py",
        '.tobytes().rstrip(b"\\x00")[-1024:]',
        ".tobytes()[-1024:]",
        "tests/test_robustness.py -k cut_short",
    ),
    (
        "contact.py's tau ranks V against |bearing|, not -|bearing|",
        "benchmarks/contact.py",
        "float(kendalltau(value, -bearing)[0])",
        "float(kendalltau(value, bearing)[0])",
        "tests/test_benchmarks.py -k contact_value",
    ),
    (
        "diva ros dies on SIGHUP (a dropped ssh session) without a zero Twist",
        "diva/robot/ros_node.py",
        "STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)",
        "STOP_SIGNALS = (signal.SIGTERM,)",
        "tests/test_ros.py -k killed",
    ),
    (
        "after rosnode kill the loop runs on, its commands after the hook's zeros",
        "diva/robot/ros_node.py",
        "loop = DriveLoop(settings, inbox, send, on_stall, rospy.core.is_shutdown_requested)",
        "loop = DriveLoop(settings, inbox, send, on_stall, rospy.is_shutdown)",
        "tests/test_ros.py -k killed",
        (
            "            if not halted.is_set():\n                _publish(",
            "            if True:\n                _publish(",
        ),
    ),
    (
        "the watchdog acts only once a period, however short the timeout",
        "diva/robot/ros_node.py",
        "                if self.last != (0.0, 0.0):\n                    self._send(0.0, 0.0)\n",
        "                pass\n",
        "tests/test_ros_loop.py",
    ),
    (
        "a frame older than the timeout is decided on, if it is new",
        "diva/robot/ros_node.py",
        "            if self._too_old(count, received):  # no frame, or none new enough",
        "            if count == seen and self._too_old(count, received):  # no frame, or none new enough",
        "tests/test_ros_loop.py",
    ),
    (
        "before the first frame the watchdog sends nothing",
        "diva/robot/ros_node.py",
        "        if age <= self.settings.timeout:\n",
        "        if age <= self.settings.timeout or not count:\n",
        "tests/test_ros_loop.py",
    ),
    (
        "a topic name rospy cannot register is taken",
        "diva/robot/ros_node.py",
        "            _check_topic(name, getattr(self, name))\n",
        "            pass\n",
        "tests/test_ros.py -k legal",
    ),
    (
        "roslaunch's __name:= and remapping arguments reach argparse",
        "diva/cli/__init__.py",
        "    if command is None or argv[command] not in ROS_COMMANDS:",
        "    if True:",
        "tests/test_ros.py -k killed",
    ),
    (
        "diva live warns of a fitted camera frame on every frame",
        "diva/robot/live.py",
        "            if note and not fitted:",
        "            if note:",
        "tests/test_live.py -k another_size",
    ),
    (
        "diva ros fits a camera of another size without a word",
        "diva/robot/ros_node.py",
        "            if note and not self.fitted:",
        "            if False:",
        "tests/test_ros.py -k inbox",
    ),
    (
        "the vector env checks each arena's action only as that arena steps",
        "diva_gym/vector_env.py",
        "        self._check_actions(actions)\n",
        "",
        "tests/test_vector_env.py -k bad_action",
    ),
    (
        "the start_distance reset option is read with float()",
        "arena/sim.py",
        "if start_distance is None else start_distance\n",
        "if start_distance is None else float(start_distance)\n",
        "tests/test_follow_env.py -k bad_reset_options",
    ),
    (
        "start_distance is checked against the default camera, before the camera given",
        "diva_gym/follow_env.py",
        "        config = ArenaConfig(layout=layout, delta_px=delta_px)\n",
        "        config = ArenaConfig(layout=layout, delta_px=delta_px, start_distance=start_distance)\n",
        "tests/test_follow_env.py -k checked_against_the_camera",
    ),
    (
        "the dock's start_distances are not checked against the camera's range when it is made",
        "diva_gym/dock_env.py",
        "        if high > self.config.camera.max_range:",
        "        if False:",
        "tests/test_dock_env.py -k bad_arguments",
    ),
    (
        "an error in a vector env's arena is not numbered",
        "diva_gym/vector_env.py",
        '            exc.add_note(f"in arena {self._first_arena + i} of {type(self).__name__}")',
        '            exc.add_note(f"in arena {i} of {type(self).__name__}")',
        "tests/test_vector_env.py -k numbered_as_the_vector_env",
    ),
    (
        "a vector env's seed of the wrong kind is taken as a list of seeds",
        "diva_gym/vector_env.py",
        'not hasattr(seed, "__iter__") or not all(one(s) for s in seed)',
        'not hasattr(seed, "__iter__")',
        "tests/test_vector_env.py -k wrong_kind",
    ),
    (
        "diva evaluate's results.json records no commit",
        "diva/experiments/paper.py",
        '        "provenance": run.record(),\n',
        "",
        "tests/test_cli.py -k evaluate_writes",
    ),
    (
        "a package installed inside somebody's repository records that repository's commit",
        "diva/experiments/provenance.py",
        'if Path(_git(root, "rev-parse", "--show-toplevel")).resolve() != root:',
        "if False:",
        "tests/test_benchmarks.py -k inside_another",
    ),
    (
        "an output replaces a file of another kind (a user's footage or notes)",
        "diva/cli/common.py",
        "if replaces is not None and target.is_file() and not _is_one(target, replaces[1]):",
        "if False:",
        "tests/test_robustness.py -k another_kind",
    ),
    (
        "an output is renamed over a device or a pipe",
        "diva/cli/common.py",
        "    if target.exists() and not target.is_file():\n",
        "    if False:\n",
        "tests/test_robustness.py -k device_or_a_pipe",
    ),
    (
        "diva run's own MP4 (read back as FMP4) is not recognised, so a rerun is refused",
        "diva/cli/common.py",
        'video_coded_as("mp4v", "FMP4")',
        'video_coded_as("mp4v")',
        "tests/test_robustness.py -k its_own_kind",
    ),
    (
        "KeypointGrid's threshold can be changed after its detector was made",
        "diva/method/features.py",
        "    @property\n    def threshold(self) -> int:\n        return self._threshold\n",
        "    @property\n    def threshold(self) -> int:\n        return self._threshold\n\n"
        "    @threshold.setter\n    def threshold(self, value) -> None:\n        self._threshold = value\n",
        "tests/test_features.py -k read_only",
    ),
    (
        "a RankSVM fit cut short by max_iter is silent",
        "diva/method/ranking.py",
        "    converged = iterations < max_iter or np.linalg.norm(result.jac) <= target\n",
        "    converged = True\n",
        "tests/test_ranking.py -k cut_short",
    ),
    (
        "a model's .npz is renamed into place before its .json copy is written",
        "diva/method/model_file.py",
        "    atomic_write_all([(path, lambda f: np.savez(f, **members)), "
        "(copy, lambda f: f.write(text.encode()))])\n",
        "    atomic_write_all([(path, lambda f: np.savez(f, **members))])\n"
        "    atomic_write_all([(copy, lambda f: f.write(text.encode()))])\n",
        "tests/test_logs.py -k old_pair_whole",
    ),
    (
        "diva live and diva ros decide at 2 Hz whatever rate the model was trained at",
        "diva/cli/common.py",
        "        return float(trained) if trained is not None else CONTROL_RATE_HZ\n",
        "        return CONTROL_RATE_HZ\n",
        "tests/test_live.py -k training_rate",
    ),
    (
        "an error line quotes a value of megabytes whole",
        "diva/cli/__init__.py",
        "    if len(line) <= MAX_MESSAGE_CHARS:\n",
        "    if True:\n",
        "tests/test_robustness.py -k megabytes",
    ),
    (
        "a long video is refused by its frames, not its control steps",
        "diva/sources/trajectory.py",
        "    if len(stamps_ns) > MAX_SOURCE_FRAMES:\n",
        "    if len(stamps_ns) > MAX_CONTROL_STEPS:\n",
        "tests/test_sources.py -k long_video",
    ),
    (
        "a JSON key given twice is read as its last",
        "diva/fileio.py",
        "        if key in out:\n",
        "        if False:\n",
        "tests/test_logs.py -k given_twice",
    ),
    (
        "an image folder's steps.csv naming time_s twice is read by its last column",
        "diva/sources/images.py",
        "            if twice:  # DictReader keeps the last of two columns of one name\n",
        "            if False:\n",
        "tests/test_logs.py -k given_twice",
    ),
    (
        "an image whose size is not in a header it reads is decoded anyway",
        "diva/sources/images.py",
        "    if size is None:  # a TIFF, a WebP, ...: OpenCV's own bound is a billion pixels\n",
        "    if False:\n",
        "tests/test_robustness.py -k size_is_not_read",
    ),
    (
        "an infinite --margin, speed or time passes the parser",
        "diva/cli/common.py",
        '        if value != value or value in (float("inf"), float("-inf")):  # a speed, a margin, a time\n',
        "        if False:\n",
        "tests/test_robustness.py -k not_finite",
    ),
]


def plant(copy: Path, bug: tuple) -> None:
    _, path, old, new, _, *more = bug
    for a, b in [(old, new), *more]:
        file = copy / path
        text = file.read_text()
        if text.count(a) != 1:
            raise SystemExit(f"bug {bug[0]!r}: {a!r} occurs {text.count(a)} times in {path}")
        file.write_text(text.replace(a, b))


def caught(bug: tuple) -> tuple[bool, float]:
    """Whether the bug's tests fail with it planted, and how long they took (s)."""
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "repo"
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".git", "_build", "__pycache__", "runs"))
        plant(copy, bug)
        env = {**os.environ, "PYTHONPATH": str(copy)}
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *bug[4].split()],
            cwd=copy,
            env=env,
            capture_output=True,
            text=True,
        )
        if done.returncode == 5:  # pytest's "no tests collected": a selector that misses
            raise SystemExit(f"bug {bug[0]!r}: {bug[4]!r} selects no tests")
        return done.returncode != 0, time.perf_counter() - start


def main(argv: list[str]) -> int:
    chosen = [int(a) for a in argv] or range(1, len(BUGS) + 1)
    survived = 0
    for i in chosen:
        bug = BUGS[i - 1]
        hit, seconds = caught(bug)
        survived += not hit
        print(
            f"{i:2d}. {'caught  ' if hit else 'SURVIVED'} {bug[0]}  ({bug[4]}, {seconds:.0f} s)", flush=True
        )
    print(f"{len(chosen) - survived} of {len(chosen)} caught")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
