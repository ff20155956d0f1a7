"""bag_recover (issue 10, item 3) on simulator bags cut at chosen bytes (no ROS graph).

A bag cut anywhere must recover to exactly what the recorder would have written had it stopped
cleanly after the last step it held complete: compared byte for byte with the simulator's first K
steps written through the same BagWriter/StepWriter. Graph-level: tests/graph/test_recover.py.
"""
import collections
import os
import pathlib
import sys

import pytest

if not os.environ.get('AMENT_PREFIX_PATH') and os.path.isdir(
        os.path.join(sys.prefix, 'share', 'ament_index')):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix  # the venv is the ament prefix here

pytest.importorskip('rosbags')
pytest.importorskip('mcap_ros2')

from bagcheck import read_with_all_readers, sim_steps  # noqa: E402

from imftc_bringup import bag_recover  # noqa: E402
from imftc_common import contract as C  # noqa: E402
from imftc_common.bag import BagError, BagReader, BagWriter  # noqa: E402
from imftc_bringup.scenario import load  # noqa: E402
from imftc_common.steps import StepWriter  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
SMOKE = ROOT / 'ros_ws' / 'scenarios' / 'smoke.yaml'


@pytest.fixture(scope='module')
def sim(tmp_path_factory):
    """The simulator's smoke bag (EKF) and its payloads per step."""
    scn = load(str(SMOKE))
    steps = sim_steps(SMOKE)
    path = tmp_path_factory.mktemp('rec') / 'sim.mcap'
    first_k_bag(path, scn, steps, len(steps))
    return scn, steps, path


def first_k_bag(path, scn, steps, k):
    """The bag of steps 0..k-1, written as the recorder/simulator write it."""
    with BagWriter(path, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
        for j in range(k):
            sw.add_step(j, steps[j])
    return path


def test_a_finalised_bag_recovers_to_itself(sim, tmp_path, bad_inputs):
    _scn, _steps, path = sim
    out = tmp_path / 'again.mcap'
    assert bag_recover.main([str(path), '--out', str(out)]) == 0
    assert out.read_bytes() == path.read_bytes()


def test_cut_bags_recover_every_complete_step(sim, tmp_path, bad_inputs, capsys):
    scn, steps, path = sim
    data = path.read_bytes()
    n_topics = len(C.ALL_TOPICS)
    for frac in (0.15, 0.5, 0.77, 0.999):
        cut = int(len(data) * frac)
        src = tmp_path / f'cut{cut}.mcap'
        src.write_bytes(data[:cut])
        with pytest.raises(BagError, match='truncated'):
            BagReader(src)                      # what the user starts with
        # what mcap's stream reader gets out of the cut file, complete steps counted
        held = list(BagReader(src, allow_truncated=True).messages())
        per_stamp = collections.Counter(m[2] for m in held)
        k = 0
        while per_stamp[k * scn.run.Ts_ns] == n_topics:
            k += 1
        assert 0 < k <= len(steps)        # 99.9 %: only the summary is cut
        out = tmp_path / f'rec{cut}.mcap'
        assert bag_recover.main([str(src), '--out', str(out), '--complete-only']) == 0
        assert f'{k} complete steps of {len(steps)}' in capsys.readouterr().out
        # byte for byte the bag a clean stop after step k-1 would have left
        assert out.read_bytes() == first_k_bag(tmp_path / 'want.mcap', scn, steps, k).read_bytes()
        got = read_with_all_readers(out)
        assert len(got) == k * n_topics
        # default: the messages of the incomplete step(s) after them are kept too
        keep = tmp_path / f'keep{cut}.mcap'
        assert bag_recover.main([str(src), '--out', str(keep)]) == 0
        assert sorted(m[:3] for m in BagReader(keep).messages()) == sorted(m[:3] for m in held)
        read_with_all_readers(keep)
    bad_inputs.add('file', 'bag cut short at 15/50/77/99.9 % of its bytes (recorder killed, disk '
                   'full)', 'BagReader refuses it naming the file ("truncated"); bag_recover '
                   'writes a finalised bag of every complete step, byte-identical to a clean '
                   'stop there, opened by rosbags, mcap SeekingReader and mcap-ros2-support')


@pytest.mark.parametrize('case', ['missing', 'directory', 'empty', 'not_mcap', 'header_only',
                                  'no_step', 'out_is_input', 'unknown_argument', 'no_argument'])
def test_bag_recover_bad_inputs(case, sim, tmp_path, bad_inputs, capsys):
    _scn, _steps, path = sim
    data = path.read_bytes()
    bag = tmp_path / 'in.mcap'
    args = None
    if case == 'missing':
        what, want, code = 'a bag path that does not exist', 'no such file', 2
    elif case == 'directory':
        bag = tmp_path
        what, want, code = 'a directory instead of a bag', 'is a directory', 2
    elif case == 'empty':
        bag.write_bytes(b'')
        what, want, code = 'an empty file', 'empty file', 2
    elif case == 'not_mcap':
        bag.write_text('scenario: {}\n')
        what, want, code = 'a text file', 'not an MCAP file', 2
    elif case == 'header_only':
        r = BagReader(path)
        first_meta = min(mi.offset for mi in r._metadata_indexes)
        bag.write_bytes(data[:first_meta])
        what, want, code = 'a bag cut before its scenario metadata', 'no imftc_scenario', 2
    elif case == 'no_step':
        r = BagReader(path)
        first_chunk = min(ci.chunk_start_offset for ci in r._chunk_indexes)
        bag.write_bytes(data[:first_chunk + 100])
        what, want, code = 'a bag cut inside its first chunk', 'not one complete step', 1
    elif case == 'out_is_input':
        bag.write_bytes(data)
        args = [str(bag), '--out', str(bag)]
        what, want, code = '--out equal to the input bag', 'must not be the input', 2
    elif case == 'unknown_argument':
        args = [str(path), '--frobnicate']
        what, want, code = 'an unknown argument', 'unrecognized arguments', 2
    else:
        args = []
        what, want, code = 'no bag argument', 'required', 2
    if args is None:
        args = [str(bag), '--out', str(tmp_path / 'out.mcap')]
    assert bag_recover.main(args) == code
    err = capsys.readouterr().err.strip()
    assert want in err, err
    assert len(err.splitlines()) <= 2, err     # argparse: usage line + the error line
    assert not (tmp_path / 'out.mcap').exists() and not list(tmp_path.glob('*.part'))
    if case == 'out_is_input':
        assert bag.read_bytes() == data                 # the input is untouched
    bad_inputs.add('file' if 'argument' not in case and case != 'out_is_input' else 'argument',
                   f'bag_recover: {what}', f'exit {code}, one line: "{err.splitlines()[-1]}"')
