"""Bag helpers shared by replay, re-observation and the tests (no ROS)."""
from __future__ import annotations

import contextlib
import heapq
import pathlib
import tempfile

from imftc_common import contract as C
from imftc_common.bag import BagError, BagReader, BagWriter
from imftc_bringup.scenario import parse
from imftc_common.steps import SCENARIO_METADATA, StepWriter


def _scenario_text(path):
    """(yaml text, file name) of the scenario stored in a bag's metadata; BagError if none."""
    with BagReader(path) as r:
        meta = r.metadata().get(SCENARIO_METADATA)
    if not meta or 'yaml' not in meta:
        raise BagError(f'{path}: no {SCENARIO_METADATA} metadata (not an imftc run bag)')
    # the name only names the file: no directory part can come from a bag
    return meta['yaml'], pathlib.Path(meta.get('name') or 'scenario').name + '.yaml'


def write_bag_scenario(path, out_dir) -> str:
    """Write the bag's scenario to ``out_dir/<name>.yaml`` (the caller owns the directory: the
    nodes of a re-observation read the file); returns its path."""
    text, name = _scenario_text(path)
    out = pathlib.Path(out_dir) / name
    out.write_text(text)
    return str(out)


@contextlib.contextmanager
def bag_scenario(path):
    """``with bag_scenario(bag) as (scn, file):`` the Scenario stored in a bag's metadata and a
    file holding its text (Scenario.path: steps.scenario_metadata reads it), in a temporary
    directory removed on exit. BagError if the bag has no scenario."""
    import yaml
    text, name = _scenario_text(path)
    with tempfile.TemporaryDirectory(prefix='imftc-') as d:
        f = pathlib.Path(d) / name
        f.write_text(text)
        yield parse(yaml.safe_load(text), str(f)), str(f)


def merge_replace(original, replacement, out, topic: str) -> int:
    """Write `out` = `original` with `topic` taken from `replacement` (canonical step order).

    Returns the number of steps written. Re-observing a bag with the observer that recorded it
    must reproduce the original file byte for byte through this function.
    """
    with bag_scenario(original) as (scn, _), BagReader(original) as src, \
            BagReader(replacement) as rep:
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
    """CLI for the shell scripts: ``scenario BAG DIR`` writes the bag's scenario into DIR and
    prints the file's path; ``merge ORIGINAL REPLACEMENT OUT TOPIC`` writes OUT (see
    merge_replace)."""
    import sys
    argv = sys.argv[1:] if argv is None else argv
    try:
        if len(argv) == 3 and argv[0] == 'scenario':
            print(write_bag_scenario(argv[1], argv[2]))
            return 0
        if len(argv) == 5 and argv[0] == 'merge':
            n = merge_replace(argv[1], argv[2], argv[3], argv[4])
            print(f'bagtools: {n} steps -> {argv[3]}')
            return 0
    except (BagError, ValueError, OSError) as e:
        print(f'bagtools: {e}', file=sys.stderr)
        return 2
    print('usage: bagtools scenario BAG DIR | merge ORIGINAL REPLACEMENT OUT TOPIC',
          file=sys.stderr)
    return 2


if __name__ == '__main__':
    raise SystemExit(main())
