"""A native vector env's arenas shared between its own process and worker processes.

:class:`WorkerShards` is what ``ArenaVectorEnv(..., workers=k)`` runs on: the arenas are split
into k + 1 contiguous shares; the vector env's process steps the first share itself while
each of k worker processes steps another. Every share is an in-process vector env of the
same class (``workers=0``), so its arenas step exactly as they would in one process; the
seeds, the actions and the order of the infos are the vector env's. The observations, the
rewards, the terminations and the truncations are written into buffers in shared memory;
only the infos travel in the answers.

Messages go through shared memory too (:class:`Channel`): on the 2-core VMs this was built
on, a message through a pipe between two processes took 150-480 us (timed by hand), a
third of the time of stepping an arena, while a sequence number in shared memory is seen
within 2 us by a process that is spinning on it. A worker waiting for the next request
polls for ``SPIN_SECONDS`` (0.5 ms) before it sleeps: long enough to catch the next step
of a loop that only steps. When its last request came later than that (a policy ran
between the steps, as SB3's does), it sleeps at once instead (:func:`request_spin`), and
leaves the core to the policy (``benchmarks/env_speed.py`` times both). The vector env,
which has nothing else to do while its workers finish a step, polls for up to
``ANSWER_SPIN_SECONDS`` (50 ms).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import pickle
import signal
import time
import traceback
from typing import Any

import numpy as np

SPIN_SECONDS = 0.0005  # how long a worker waiting for a request polls before it sleeps
RETRY_EVERY = 16  # late requests in a row after which a worker that stopped polling polls again
ANSWER_SPIN_SECONDS = 0.05  # how long the vector env waiting for its workers polls
MESSAGE_BYTES = 1 << 20  # a message's room in shared memory; a longer one goes through a pipe


class Channel:
    """Messages from one process to another, as bytes in a shared buffer.

    ``put`` writes a message and raises a semaphore; ``get`` polls the message count for up
    to ``SPIN_SECONDS`` (so a message sent soon after is read without a wake-up), then waits
    on the semaphore, which also orders the reads after the writes. A message longer than
    ``MESSAGE_BYTES`` goes through a pipe instead. Each process closes the pipe's end it does
    not use (:meth:`keep_reader`, :meth:`keep_writer`), so that a reader whose writer has
    exited sees the pipe end rather than waiting.
    """

    def __init__(self, ctx) -> None:
        self._capacity = MESSAGE_BYTES
        self._data = ctx.RawArray(ctypes.c_uint8, self._capacity)
        self._control = ctx.RawArray(ctypes.c_int64, 2)  # [messages put, length or -1]
        self._ready = ctx.Semaphore(0)
        self._reader, self._writer = ctx.Pipe(duplex=False)
        self._taken = 0

    def keep_reader(self) -> None:
        self._writer.close()

    def keep_writer(self) -> None:
        self._reader.close()

    def put(self, payload: bytes) -> None:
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

    def get(self, alive=None, spin: float = SPIN_SECONDS) -> bytes:
        """The next message, polled for up to ``spin`` seconds before this process sleeps on
        it; while it sleeps, ``alive()`` (if given) is asked every 0.1 s whether the writer
        still runs, and a ``ConnectionError`` is raised when it does not (after a last look:
        a writer may send, then exit)."""
        control = np.frombuffer(self._control, dtype=np.int64)
        deadline = time.perf_counter() + spin
        while control[0] == self._taken and time.perf_counter() < deadline:
            pass
        while not self._ready.acquire(timeout=0.1):
            if alive is not None and not alive() and not self._ready.acquire(False):
                raise ConnectionError("the other end of the channel has exited")
        self._taken += 1
        length = int(control[1])
        if length >= 0:
            return bytes(np.frombuffer(self._data, dtype=np.uint8)[:length])
        while not self._reader.poll(0.1):
            if alive is not None and not alive():
                raise ConnectionError("the other end of the channel exited while it sent a message")
        try:
            return self._reader.recv_bytes()
        except EOFError:
            raise ConnectionError("the other end of the channel exited while it sent a message") from None

    def close(self) -> None:
        self._reader.close()
        self._writer.close()


def encode(number: int, status: str, value: Any) -> bytes:
    """A message: its request number, "ok" or "error", and the value pickled on its own, so
    that a value that cannot be read back still leaves the number and status readable."""
    try:
        inner = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as error:  # noqa: BLE001  (a value that cannot be sent is reported instead)
        status = "error"
        inner = pickle.dumps(RuntimeError(f"{type(value).__name__} cannot be sent: {error}"))
    return pickle.dumps((number, status, inner), protocol=pickle.HIGHEST_PROTOCOL)


def encode_request(number: int, command: str, payload: Any) -> bytes:
    """A request, as :func:`encode` makes an answer, but a payload that cannot be pickled
    raises a TypeError naming the command, so that nothing is sent or run."""
    try:
        inner = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as error:  # noqa: BLE001  (pickle raises several kinds)
        raise TypeError(
            f"the vector env's {command!r} request cannot be sent to its workers: {error}"
        ) from error
    return pickle.dumps((number, command, inner), protocol=pickle.HIGHEST_PROTOCOL)


def decode(message: bytes) -> tuple[int, str, Any]:
    number, status, inner = pickle.loads(message)
    try:
        return number, status, pickle.loads(inner)
    except Exception as error:  # noqa: BLE001  (e.g. an exception class whose arguments differ)
        return number, "error", RuntimeError(f"a worker's answer could not be read: {error!r}")


class WorkerShards:
    """``num_envs`` arenas of ``vector_class``: the first share stepped in this process, the
    others by ``workers`` processes.

    ``env_kwargs`` go to each share's ``vector_class(size, workers=0, copy=False,
    **env_kwargs)``; ``observation_shape`` is the whole vector env's (num_envs, h, w, 1);
    ``context`` a :mod:`multiprocessing` start method (default: the platform's).
    ``observations`` is the shared uint8 buffer of that shape the shares write, and
    ``outcomes`` the shared rewards (float64), terminations and truncations (bool), each
    (num_envs,); ``local`` the vector env of this process's share.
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
        self._outcome_buffers = (
            ctx.RawArray(ctypes.c_double, num_envs),
            ctx.RawArray(ctypes.c_bool, 2 * num_envs),
        )
        self.outcomes = _outcome_arrays(self._outcome_buffers, num_envs)
        self._requests: list[Channel] = []
        self._answers: list[Channel] = []
        self._processes: list = []
        self._number = 0  # the current request's number; the workers' ready answers are 0
        self._unanswered: list[int | None] = []  # per worker: the request it has not answered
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
                        self._outcome_buffers,
                        observation_shape,
                    ),
                    name=f"{vector_class.__name__}-worker-{len(self._processes) + 1}",
                    daemon=True,
                )
                process.start()
                requests.keep_writer()
                answers.keep_reader()
                self._unanswered.append(0)
                self._requests.append(requests)
                self._answers.append(answers)
                self._processes.append(process)
            self.local = vector_class(self.shares[0].stop, workers=0, copy=False, **env_kwargs)
            first = self.shares[0]
            self.local._attach(self.observations[first], tuple(a[first] for a in self.outcomes), 0)
            self._gather(None)  # each worker says it is ready, or why it is not
        except BaseException:
            self.close()
            raise

    def _ask(self, command: str, payloads: list, local_call) -> list:
        """Send each worker its payload, run ``local_call()`` on this process's share
        meanwhile, and return every share's answer in share order.

        Every request is numbered. A request whose answer was left unread (by an interrupt
        between the two) is waited for before the worker gets the next one, since a channel
        holds one message at a time, and its answer is dropped: the channels stay in step
        whatever happens between a request and its answer."""
        self._number += 1
        # all, before sending any or running local_call: a payload that cannot be sent changes nothing
        messages = [encode_request(self._number, command, payload) for payload in payloads]
        sent = []
        for i, (process, channel, message) in enumerate(
            zip(self._processes, self._requests, messages, strict=True)
        ):
            earlier = self._unanswered[i]
            if earlier is not None:
                status, value = self._answer(i, earlier)
                if status == "lost":
                    sent.append(("error", value))
                    continue
            try:
                channel.put(message)
                self._unanswered[i] = self._number
                sent.append(None)
            except OSError as error:  # the worker is gone
                sent.append(("error", RuntimeError(f"{process.name} cannot be reached ({error})")))
        try:
            local = ("ok", local_call())
        except Exception as error:  # noqa: BLE001  (raised once the workers have answered)
            local = ("error", error)
        return self._gather(local, sent)

    def _gather(self, local, sent: list | None = None) -> list:
        """The workers' answers to the current request after ``local`` (this process's, or
        None); ``sent`` holds, for each worker, None, or the error that kept its request from
        it. The first error is raised once all have answered."""
        answers = [] if local is None else [local]
        for i in range(len(self._processes)):
            if sent is not None and sent[i] is not None:
                answers.append(sent[i])
                continue
            status, value = self._answer(i, self._number)
            answers.append(("error" if status == "lost" else status, value))
        for status, value in answers:
            if status == "error":
                raise value
        return [value for _, value in answers]

    def _answer(self, i: int, number: int) -> tuple[str, Any]:
        """Worker i's answer to request ``number``, earlier ones dropped; ("lost", the error
        that names it) when the worker has exited."""
        process, channel = self._processes[i], self._answers[i]
        while True:
            try:
                got, status, value = decode(channel.get(process.is_alive, ANSWER_SPIN_SECONDS))
            except ConnectionError:
                self._unanswered[i] = None
                return "lost", RuntimeError(f"{process.name} exited (code {process.exitcode})")
            if got == number:
                self._unanswered[i] = None
                return status, value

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

    def step(self, actions: np.ndarray) -> list[tuple[int, dict]]:
        """Step every share with its part of ``actions`` (int64), sent as a list of ints, which
        pickles in a fraction of an array's time; the shares write their rewards,
        terminations and truncations into ``outcomes``."""
        answers = self._ask(
            "step",
            [actions[s].tolist() for s in self.shares[1:]],
            lambda: self.local._step_entries(actions[self.shares[0]]),
        )
        return self._entries(answers)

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
                try:
                    channel.put(encode(0, "close", None))
                except OSError:
                    pass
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


def _outcome_arrays(buffers: tuple, num_envs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rewards, terminations and truncations of ``num_envs`` arenas over the shared
    buffers (num_envs doubles; 2 * num_envs bools)."""
    rewards, ends = buffers
    flags = np.frombuffer(ends, dtype=np.bool_)
    return np.frombuffer(rewards, dtype=np.float64), flags[:num_envs], flags[num_envs:]


def _work(
    requests: Channel,
    answers: Channel,
    vector_class: type,
    share: slice,
    env_kwargs,
    buffer,
    outcome_buffers,
    shape,
) -> None:
    """A worker: the arenas of ``share`` in a vector env of its own, answering the requests
    of :class:`WorkerShards` until it is told to close or the vector env's process is gone.
    Ctrl-C is left to the vector env's process, which can go on after it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    requests.keep_reader()
    answers.keep_writer()
    try:
        venv = vector_class(share.stop - share.start, workers=0, copy=False, **env_kwargs)
        outcomes = tuple(a[share] for a in _outcome_arrays(outcome_buffers, shape[0]))
        venv._attach(np.frombuffer(buffer, dtype=np.uint8).reshape(shape)[share], outcomes, share.start)
    except Exception as error:  # noqa: BLE001  (sent to the vector env, which raises it)
        answers.put(encode(0, "error", error))
        return
    answers.put(encode(0, "ok", None))
    try:
        _answer_requests(venv, requests, answers)
    finally:
        venv.close()


def with_worker_traceback(error: BaseException) -> BaseException:
    """``error`` with a note of where in this worker it was raised: a traceback does not
    pickle, so the vector env's process would otherwise show only its own frames (as
    ``multiprocessing.Pool`` does with its ``RemoteTraceback``). Python 3.11 and later show
    the note under the error; 3.10 keeps the error as it is."""
    if hasattr(error, "add_note"):
        where = "".join(traceback.format_exception(type(error), error, error.__traceback__))
        error.add_note(f"raised in {multiprocessing.current_process().name}:\n{where.rstrip()}")
    return error


def request_spin(last_wait: float, late_in_a_row: int) -> float:
    """How long (s) a worker polls for its next request, given how long it waited for the
    last one and how many requests in a row came later than ``SPIN_SECONDS``: those seconds
    if the last one came within them, else 0 (it sleeps at once), as an adaptive lock spins
    only while spinning pays. Every ``RETRY_EVERY`` late requests in a row it polls once
    more: a wait counts the worker's own wake-up, which a loaded host can make longer than
    the spin, and that must not keep a worker from polling for good."""
    if last_wait <= SPIN_SECONDS or late_in_a_row % RETRY_EVERY == 0:
        return SPIN_SECONDS
    return 0.0


def _answer_requests(venv, requests: Channel, answers: Channel) -> None:
    handlers = {
        "reset": lambda p: venv._reset_entries(list(p[0]), np.asarray(p[1]), p[2]),
        "step": lambda p: venv._step_entries(np.array(p, dtype=np.int64)),
        "render": lambda p: venv.render(),
        "call": lambda p: venv.call_at(p[0], p[1], *p[2], **p[3]),
        "set_attr": lambda p: venv.set_attr(*p),
    }
    parent = multiprocessing.parent_process()
    alive = None if parent is None else parent.is_alive
    spin, late = SPIN_SECONDS, 0
    while True:
        asked = time.perf_counter()
        try:
            message = requests.get(alive, spin)
        except ConnectionError:  # the vector env's process is gone
            return
        waited = time.perf_counter() - asked
        late = late + 1 if waited > SPIN_SECONDS else 0
        spin = request_spin(waited, late)
        number, command, payload = decode(message)
        if command == "close":
            return
        try:
            answer = encode(number, "ok", handlers[command](payload))
        except Exception as error:  # noqa: BLE001  (sent to the vector env, which raises it)
            answer = encode(number, "error", with_worker_traceback(error))
        try:
            answers.put(answer)
        except OSError:  # the vector env's process is gone
            return


__all__ = [
    "ANSWER_SPIN_SECONDS",
    "Channel",
    "MESSAGE_BYTES",
    "RETRY_EVERY",
    "SPIN_SECONDS",
    "WorkerShards",
    "request_spin",
]
