"""Step-ordered bag writing shared by the graph's recorder and the monolithic simulator.

Messages of step k reach the recorder in whatever order the DDS delivers them. Writing them as
they come would make two bags of the same run differ in message order. ``StepWriter`` buffers
each step and writes it, in the contract's canonical topic order, as soon as every recorded topic
has delivered its message for that step and all earlier steps are written. The simulator writes
through the same class, so a graph bag and a simulator bag of the same scenario are the same
file, byte for byte.
"""
from __future__ import annotations

from imftc_common import contract as C


SCENARIO_METADATA = 'imftc_scenario'


def scenario_metadata(scn) -> dict:
    """The run's scenario, stored in every bag (graph and simulator alike) so that a bag can be
    replayed or re-observed without the file it was made from."""
    import pathlib
    return {'name': scn.run.name, 'yaml': pathlib.Path(scn.path).read_text()}


class StepWriter:
    """Buffer messages per step; write complete steps in canonical topic order."""

    def __init__(self, writer, Ts_ns: int, topics=C.ALL_TOPICS, scenario=None):
        if scenario is not None:
            writer.add_metadata(SCENARIO_METADATA, scenario_metadata(scenario))
        self.writer = writer
        self.Ts_ns = Ts_ns
        self.topics = tuple(topics)
        self.order = {t.name: i for i, t in enumerate(self.topics)}
        for t in self.topics:
            writer.add_topic(t.name, t.type_name)
        # a run's bag holds steps 0..N: a message stamped later is refused, not kept as an
        # incomplete step that flush_all would write into the bag
        self.last_k = scenario.run.n_steps if scenario is not None else None
        self.pending = {}          # k -> [payload or None per topic]
        self.next_k = 0            # first step not yet written
        self.written_steps = 0
        self.counts = {t.name: 0 for t in self.topics}

    def step_of(self, stamp_ns: int) -> int:
        k, rem = divmod(stamp_ns, self.Ts_ns)
        if rem:
            raise ValueError(f'stamp {stamp_ns} ns is not a multiple of Ts = {self.Ts_ns} ns')
        return k

    def add(self, topic: str, stamp_ns: int, payload: bytes) -> None:
        """Add one message; writes every step that became complete. Duplicates are refused."""
        k = self.step_of(stamp_ns)
        if k < self.next_k:
            raise ValueError(f'{topic}: step {k} arrived after it was written (duplicate?)')
        if self.last_k is not None and k > self.last_k:
            raise ValueError(f"{topic}: step {k} is after the run's last step {self.last_k}")
        slot = self.pending.get(k)
        if slot is None:
            slot = self.pending[k] = [None] * len(self.topics)
        i = self.order[topic]
        if slot[i] is not None:
            raise ValueError(f'{topic}: second message for step {k}')
        slot[i] = payload
        self.counts[topic] += 1
        if k == self.next_k and None not in slot:
            self._flush_complete()

    def add_step(self, k: int, payloads) -> None:
        """Fast path (simulator): all payloads of step k in canonical order."""
        stamp = k * self.Ts_ns
        w = self.writer
        for t, p in zip(self.topics, payloads):
            w.write(t.name, stamp, p)
        self.next_k = k + 1
        self.written_steps += 1
        for t in self.topics:
            self.counts[t.name] += 1

    def _flush_complete(self) -> None:
        while True:
            slot = self.pending.get(self.next_k)
            if slot is None or None in slot:
                return
            stamp = self.next_k * self.Ts_ns
            for t, p in zip(self.topics, slot):
                self.writer.write(t.name, stamp, p)
            del self.pending[self.next_k]
            self.next_k += 1
            self.written_steps += 1

    def flush_all(self) -> int:
        """At the end (or on abort): write what is left, step by step, topic order kept.

        Returns the number of incomplete steps written (0 on a clean run). Nothing received is
        dropped: an aborted run's bag holds every message the recorder got, unless the writer
        has failed (disk full: BagWriter closed itself, and nothing more can be written).
        """
        if getattr(self.writer, 'closed', False):
            return 0
        self._flush_complete()
        partial = 0
        for k in sorted(self.pending):
            stamp = k * self.Ts_ns
            for t, p in zip(self.topics, self.pending[k]):
                if p is not None:
                    self.writer.write(t.name, stamp, p)
            partial += 1
        self.pending.clear()
        return partial
