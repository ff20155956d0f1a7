"""Bag helpers shared by replay, re-observation and the tests (no ROS)."""
from __future__ import annotations

import heapq
import pathlib
import tempfile

from imftc_common import contract as C
from imftc_common.bag import BagError, BagReader, BagWriter
from imftc_bringup.scenario import parse
from imftc_common.steps import SCENARIO_METADATA, StepWriter


def bag_scenario(path):
    """(Scenario, yaml text) stored in a bag's metadata; BagError if the bag has none."""
    import yaml
    r = BagReader(path)
    meta = r.metadata().get(SCENARIO_METADATA)
    if not meta or 'yaml' not in meta:
        raise BagError(f'{path}: no {SCENARIO_METADATA} metadata (not an imftc run bag)')
    text = meta['yaml']
    name = meta.get('name', 'scenario')
    tmp = pathlib.Path(tempfile.mkdtemp(prefix='imftc-')) / f'{name}.yaml'
    tmp.write_text(text)
    return parse(yaml.safe_load(text), str(tmp)), str(tmp)


def merge_replace(original, replacement, out, topic: str) -> int:
    """Write `out` = `original` with `topic` taken from `replacement` (canonical step order).

    Returns the number of steps written. Re-observing a bag with the observer that recorded it
    must reproduce the original file byte for byte through this function.
    """
    scn, _ = bag_scenario(original)
    src = BagReader(original)
    rep = BagReader(replacement)
    if topic not in rep.topics():
        raise BagError(f'{replacement}: lacks {topic}')
    topics = [t for t in C.ALL_TOPICS if t.name in src.topics() or t.name == topic]
    with BagWriter(out, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, topics, scenario=scn)
        keep = src.messages([t.name for t in topics if t.name != topic])
        for name, _type, stamp, data in heapq.merge(keep, rep.messages([topic]),
                                                    key=lambda m: m[2]):
            sw.add(name, stamp, data)
        sw.flush_all()
        return sw.next_k


def main(argv=None) -> int:
    """CLI for the shell scripts: ``scenario BAG`` prints the path of the bag's scenario file;
    ``merge ORIGINAL REPLACEMENT OUT TOPIC`` writes OUT (see merge_replace)."""
    import sys
    argv = sys.argv[1:] if argv is None else argv
    try:
        if len(argv) == 2 and argv[0] == 'scenario':
            print(bag_scenario(argv[1])[1])
            return 0
        if len(argv) == 5 and argv[0] == 'merge':
            n = merge_replace(argv[1], argv[2], argv[3], argv[4])
            print(f'bagtools: {n} steps -> {argv[3]}')
            return 0
    except (BagError, ValueError) as e:
        print(f'bagtools: {e}', file=sys.stderr)
        return 2
    print('usage: bagtools scenario BAG | merge ORIGINAL REPLACEMENT OUT TOPIC', file=sys.stderr)
    return 2


if __name__ == '__main__':
    raise SystemExit(main())
