"""A native vector env's arenas shared between its own process and worker processes.

:class:`WorkerShards` is what ``ArenaVectorEnv(..., workers=k)`` runs on: the arenas are split
into k + 1 contiguous shares; the vector env's process steps the first share itself while
each of k worker processes steps another. Every share is an in-process vector env of the
same class (``workers=0``), so its arenas step exactly as they would in one process; the
seeds, the actions and the order of the infos are the vector env's. The observations are
written into one buffer in shared memory.

Messages go through shared memory too (:class:`Channel`): on the 2-core VMs this was built
on, a message through a pipe between two processes took 150-480 us, a third of the time of
stepping an arena, while a sequence number in shared memory is seen within 2 us by a process
that is spinning on it. A worker waiting for the next request polls for ``SPIN_SECONDS``
(0.5 ms) before it sleeps: long enough to catch the next step of a loop that only steps,
short enough to leave the core to a policy that runs between steps
(``benchmarks/env_speed.py`` times both). The vector env, which has nothing else to do
while its workers finish a step, polls for up to ``ANSWER_SPIN_SECONDS`` (50 ms).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import pickle
import time
from typing import Any

import numpy as np

SPIN_SECONDS = 0.0005  # how long a worker waiting for a request polls before it sleeps
ANSWER_SPIN_SECONDS = 0.05  # how long the vector env waiting for its workers polls
MESSAGE_BYTES = 1 << 20  # a message's room in shared memory; a longer one goes through a pipe


class Channel:
    """Messages from one process to another: pickled into a shared buffer.

    ``put`` writes a message and raises a semaphore; ``get`` polls the message count for up
    to ``SPIN_SECONDS`` (so a message sent soon after is read without a wake-up), then waits
    on the semaphore, which also orders the reads after the writes. A message longer than
    ``MESSAGE_BYTES`` goes through a pipe instead.
    """

    def __init__(self, ctx) -> None:
        self._capacity = MESSAGE_BYTES
        self._data = ctx.RawArray(ctypes.c_uint8, self._capacity)
        self._control = ctx.RawArray(ctypes.c_int64, 2)  # [messages put, length or -1]
        self._ready = ctx.Semaphore(0)
        self._reader, self._writer = ctx.Pipe(duplex=False)
        self._taken = 0

    def put(self, message: Any) -> None:
        payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        control = np.frombuffer(self._control, dtype=np.int64)
        if len(payload) <= self._capacity:
            np.frombuffer(self._data, dtype=np.uint8)[: len(payload)] = np.frombuffer(payload, np.uint8)
            control[1] = len(payload)
            control[0] += 1
            self._ready.release()
        else:  # announced first: the reader must be reading while the pipe fills
            control[1] = -1
            control[0] += 1
            self._ready.release()
            self._writer.send_bytes(payload)

    def get(self, alive=None, spin: float = SPIN_SECONDS) -> Any:
        """The next message, polled for up to ``spin`` seconds before this process sleeps on
        it; while it sleeps, ``alive()`` (if given) is asked every 0.1 s whether the writer
        still runs, and a ``ConnectionError`` is raised when it does not."""
        control = np.frombuffer(self._control, dtype=np.int64)
        deadline = time.perf_counter() + spin
        while control[0] == self._taken and time.perf_counter() < deadline:
            pass
        while not self._ready.acquire(timeout=0.1):
            if alive is not None and not alive():
                raise ConnectionError("the other end of the channel has exited")
        self._taken += 1
        length = int(control[1])
        if length < 0:
            return pickle.loads(self._reader.recv_bytes())
        return pickle.loads(bytes(np.frombuffer(self._data, dtype=np.uint8)[:length]))

    def close(self) -> None:
        self._reader.close()
        self._writer.close()


class WorkerShards:
    """``num_envs`` arenas of ``vector_class``: the first share stepped in this process, the
    others by ``workers`` processes.

    ``env_kwargs`` go to each share's ``vector_class(size, workers=0, copy=False,
    **env_kwargs)``; ``observation_shape`` is the whole vector env's (num_envs, h, w, 1);
    ``context`` a :mod:`multiprocessing` start method (default: the platform's).
    ``observations`` is the shared uint8 buffer of that shape the shares write; ``local`` the
    vector env of this process's share.
    """

    def __init__(
        self,
        vector_class: type,
        num_envs: int,
        workers: int,
        env_kwargs: dict[str, Any],
        observation_shape: tuple[int, ...],
        context: str | None = None,
    ) -> None:
        ctx = multiprocessing.get_context(context)
        bounds = np.linspace(0, num_envs, workers + 2).round().astype(int).tolist()
        self.shares = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._buffer = ctx.RawArray(ctypes.c_uint8, int(np.prod(observation_shape)))
        self.observations = np.frombuffer(self._buffer, dtype=np.uint8).reshape(observation_shape)
        self._requests: list[Channel] = []
        self._answers: list[Channel] = []
        self._processes: list = []
        try:
            for share in self.shares[1:]:
                requests, answers = Channel(ctx), Channel(ctx)
                process = ctx.Process(
                    target=_work,
                    args=(
                        requests,
                        answers,
                        vector_class,
                        share,
                        env_kwargs,
                        self._buffer,
                        observation_shape,
                    ),
                    name=f"{vector_class.__name__}-worker-{len(self._processes) + 1}",
                    daemon=True,
                )
                process.start()
                self._requests.append(requests)
                self._answers.append(answers)
                self._processes.append(process)
            self.local = vector_class(self.shares[0].stop, workers=0, copy=False, **env_kwargs)
            self.local._attach(self.observations[self.shares[0]], 0)
            self._gather(None)  # each worker says it is ready, or why it is not
        except BaseException:
            self.close()
            raise

    def _ask(self, command: str, payloads: list, local_call) -> list:
        """Send each worker its payload, run ``local_call()`` on this process's share
        meanwhile, and return every share's answer in share order."""
        for channel, payload in zip(self._requests, payloads, strict=True):
            channel.put((command, payload))
        try:
            local = ("ok", local_call())
        except Exception as error:  # noqa: BLE001  (raised once the workers have answered)
            local = ("error", error)
        return self._gather(local)

    def _gather(self, local) -> list:
        """The workers' answers after ``local`` (this process's, or None); the first error is
        raised once all have answered, so that the channels stay in step."""
        answers = [] if local is None else [local]
        for process, channel in zip(self._processes, self._answers, strict=True):
            try:
                answers.append(channel.get(process.is_alive, ANSWER_SPIN_SECONDS))
            except ConnectionError:
                answers.append(("error", RuntimeError(f"{process.name} exited (code {process.exitcode})")))
        for status, value in answers:
            if status == "error":
                raise value
        return [value for _, value in answers]

    def _entries(self, answers: list) -> list[tuple[int, dict]]:
        """The shares' (arena, info) pairs, the arenas numbered in the whole vector env."""
        return [
            (share.start + i, info)
            for share, part in zip(self.shares, answers, strict=True)
            for i, info in part
        ]

    # -- the vector env's requests -------------------------------------------------------------
    def reset(self, seeds: list, mask: np.ndarray, options: dict | None) -> list[tuple[int, dict]]:
        first = self.shares[0]
        answers = self._ask(
            "reset",
            [(seeds[s], mask[s], options) for s in self.shares[1:]],
            lambda: self.local._reset_entries(seeds[first], mask[first], options),
        )
        return self._entries(answers)

    def step(
        self, actions: np.ndarray, rewards: np.ndarray, terminations: np.ndarray, truncations: np.ndarray
    ) -> list[tuple[int, dict]]:
        """Step every share with its part of ``actions``; their rewards, terminations and
        truncations are written into the three arrays."""
        answers = self._ask(
            "step",
            [actions[s] for s in self.shares[1:]],
            lambda: _stepped(self.local, actions[self.shares[0]]),
        )
        for share, (_, reward, terminated, truncated) in zip(self.shares, answers, strict=True):
            rewards[share], terminations[share], truncations[share] = reward, terminated, truncated
        return self._entries([entries for entries, *_ in answers])

    def render(self) -> tuple:
        answers = self._ask("render", [None] * len(self._processes), self.local.render)
        return tuple(picture for part in answers for picture in part)

    def call(self, arenas: list[int], name: str, args: tuple, kwargs: dict) -> tuple:
        """``call_at`` on the numbered arenas (ascending), each in the share that holds it."""
        local = [[i - s.start for i in arenas if s.start <= i < s.stop] for s in self.shares]
        answers = self._ask(
            "call",
            [(part, name, args, kwargs) for part in local[1:]],
            lambda: self.local.call_at(local[0], name, *args, **kwargs),
        )
        return tuple(value for part in answers for value in part)

    def set_attr(self, name: str, values: list) -> None:
        first = self.shares[0]
        self._ask(
            "set_attr",
            [(name, values[s]) for s in self.shares[1:]],
            lambda: self.local.set_attr(name, values[first]),
        )

    def close(self) -> None:
        """Stop the workers (those that do not stop within 5 s are terminated)."""
        for process, channel in zip(self._processes, self._requests, strict=True):
            if process.is_alive():
                channel.put(("close", None))
        for process in self._processes:
            process.join(5)
            if process.is_alive():
                process.terminate()
                process.join()
        for channel in self._requests + self._answers:
            channel.close()
        self._requests, self._answers, self._processes = [], [], []
        local = getattr(self, "local", None)
        if local is not None:
            local.close()
            self.local = None


def _stepped(venv, actions: np.ndarray) -> tuple:
    """A share's step: its (arena, info) pairs, rewards, terminations and truncations."""
    entries = venv._step_entries(actions)
    return entries, venv._rewards.copy(), venv._terminations.copy(), venv._truncations.copy()


def _work(
    requests: Channel, answers: Channel, vector_class: type, share: slice, env_kwargs, buffer, shape
) -> None:
    """A worker: the arenas of ``share`` in a vector env of its own, answering the requests
    of :class:`WorkerShards` until it is told to close."""
    try:
        venv = vector_class(share.stop - share.start, workers=0, copy=False, **env_kwargs)
        venv._attach(np.frombuffer(buffer, dtype=np.uint8).reshape(shape)[share], share.start)
    except Exception as error:  # noqa: BLE001  (sent to the vector env, which raises it)
        answers.put(("error", error))
        return
    answers.put(("ok", None))
    handlers = {
        "reset": lambda p: venv._reset_entries(list(p[0]), np.asarray(p[1]), p[2]),
        "step": lambda p: _stepped(venv, p),
        "render": lambda p: venv.render(),
        "call": lambda p: venv.call_at(p[0], p[1], *p[2], **p[3]),
        "set_attr": lambda p: venv.set_attr(*p),
    }
    parent = multiprocessing.parent_process()
    try:
        while True:
            try:
                command, payload = requests.get(None if parent is None else parent.is_alive)
            except ConnectionError:  # the vector env's process is gone
                break
            if command == "close":
                break
            try:
                answers.put(("ok", handlers[command](payload)))
            except Exception as error:  # noqa: BLE001  (sent to the vector env, which raises it)
                answers.put(("error", error))
    except KeyboardInterrupt:  # the user's Ctrl-C reaches the workers too: the vector env handles it
        pass
    finally:
        venv.close()


__all__ = ["ANSWER_SPIN_SECONDS", "Channel", "MESSAGE_BYTES", "SPIN_SECONDS", "WorkerShards"]
