"""Recover a bag cut short (recorder SIGKILLed, disk full, power cut) into a finalised one.

Not in the paper (recording infrastructure). The recorder's writer (imftc_common.bag.BagWriter)
writes every finished chunk with its message indexes in one piece; a killed recorder leaves a
file without summary or footer, which rosbag2, ``rosbags`` and mcap's SeekingReader refuse. This
tool reads what can be read with mcap's StreamReader (``BagReader(allow_truncated=True)``: every
complete chunk up to the cut or the first corrupt record), and writes the messages again through
the project's own BagWriter and StepWriter, with the scenario metadata of the original. So:

* a recovered bag is what the recorder would have written had it stopped cleanly after the last
  step it received completely: byte for byte (a finalised bag recovers to itself);
* incomplete steps after the last complete one (a chunk boundary falls inside a step) are kept
  after it, as the recorder keeps them on an abort, unless ``--complete-only``.

Usage: ``bag_recover.sh BAG [--out FIXED] [--complete-only]`` (default FIXED:
``BAG-without-.mcap.recovered.mcap``). Exit codes: 0 recovered, 1 nothing to recover (not one
complete step), 2 bad input (missing/unreadable file, not an imftc bag, bad arguments).
"""
from __future__ import annotations

import argparse
import os
import sys

from imftc_common import contract as C
from imftc_common.bag import BagError, BagReader, BagWriter
from imftc_common.steps import SCENARIO_METADATA, StepWriter


class NothingToRecover(RuntimeError):
    """The file holds no complete step."""


def default_out(bag: str) -> str:
    base = bag[:-5] if bag.endswith('.mcap') else bag
    return base + '.recovered.mcap'


def _scenario(reader: BagReader, path: str):
    """The run's scenario from the bag's metadata (parsed as the recorder's was)."""
    import pathlib
    import tempfile

    import yaml
    from imftc_bringup.scenario import ScenarioError, parse
    meta = reader.metadata().get(SCENARIO_METADATA)
    if not meta or 'yaml' not in meta:
        raise BagError(f'{path}: no {SCENARIO_METADATA} metadata before the cut (not an imftc '
                       'run bag, or cut before it)')
    name = meta.get('name', 'scenario')
    tmp = pathlib.Path(tempfile.mkdtemp(prefix='imftc-recover-')) / f'{name}.yaml'
    tmp.write_text(meta['yaml'])
    try:
        return parse(yaml.safe_load(meta['yaml']), str(tmp))
    except (ScenarioError, yaml.YAMLError) as e:
        raise BagError(f'{path}: stored scenario unreadable ({e})') from None


def recover(bag: str, out: str, complete_only: bool = False) -> dict:
    """Write `out` from what `bag` holds; returns figures (steps, messages, dropped, cut)."""
    if os.path.abspath(out) == os.path.abspath(bag):
        raise BagError(f'{out}: the output must not be the input (it is read while written)')
    r = BagReader(bag, allow_truncated=True)
    try:
        scn = _scenario(r, bag)
        present = r.topics()
        topics = [t for t in C.ALL_TOPICS if t.name in present]
        unknown = sorted(set(present) - {t.name for t in topics})
        if unknown:
            raise BagError(f'{bag}: topics outside the contract: {", ".join(unknown)}')
        # Steps complete in the source: counted first, so that --complete-only never writes an
        # incomplete step and the StepWriter never holds more than one step's worth.
        # (one message per topic and step: the StepWriter below refuses a second one)
        seen = {}
        for _name, _ty, stamp, _data in r.messages():
            seen[stamp] = seen.get(stamp, 0) + 1
        n_complete = 0
        while seen.get(n_complete * scn.run.Ts_ns, 0) >= len(topics):
            n_complete += 1
        if n_complete == 0:
            raise NothingToRecover(f'{bag}: not one complete step before the cut '
                                   f'({sum(seen.values())} messages)')
        tmp = out + '.part'
        kept = dropped = 0
        try:
            with BagWriter(tmp, overwrite=True) as w:
                sw = StepWriter(w, scn.run.Ts_ns, topics, scenario=scn)
                for name, _ty, stamp, data in r.messages():
                    if complete_only and stamp >= n_complete * scn.run.Ts_ns:
                        dropped += 1
                        continue
                    sw.add(name, stamp, data)
                    kept += 1
                partial = sw.flush_all()
            os.replace(tmp, out)    # never a half-written output under the final name
        except OSError as e:
            raise BagError(f'{out}: cannot write ({e.strerror})') from None
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return {'steps': n_complete, 'messages': kept, 'dropped': dropped,
                'partial_steps': partial, 'truncated': r.truncated, 'stop': r.stop_reason,
                'last_step': scn.run.n_steps}
    finally:
        r.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bag_recover.sh', description=__doc__.splitlines()[0])
    ap.add_argument('bag', help='the MCAP file to recover')
    ap.add_argument('--out', help='finalised output (default: BAG.recovered.mcap)')
    ap.add_argument('--complete-only', action='store_true',
                    help='drop the messages of incomplete steps after the last complete one')
    try:
        a = ap.parse_args(argv)
    except SystemExit as e:         # argparse: usage error -> 2, --help -> 0
        return int(e.code or 0)
    out = a.out or default_out(a.bag)
    try:
        f = recover(a.bag, out, a.complete_only)
    except BagError as e:
        print(f'bag_recover: {e}', file=sys.stderr)
        return 2
    except NothingToRecover as e:
        print(f'bag_recover: {e}', file=sys.stderr)
        return 1
    except ValueError as e:     # StepWriter: a stamp off the grid, a duplicate
        print(f'bag_recover: {a.bag}: not a lockstep run bag ({e})', file=sys.stderr)
        return 2
    state = f"truncated, {f['stop']}" if f['truncated'] else 'finalised already'
    extra = (f", {f['dropped']} messages of incomplete steps dropped" if f['dropped']
             else f", {f['partial_steps']} incomplete step(s) kept after them"
             if f['partial_steps'] else '')
    print(f"bag_recover: {a.bag} ({state}): {f['steps']} complete steps of "
          f"{f['last_step'] + 1}{extra} -> {out}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
