"""bagtools: the scenario stored in a bag, and merge_replace, leave no file behind."""
from __future__ import annotations

import os
import tempfile

import pytest

from imftc_bringup import bagtools, sim
from imftc_common.bag import BagError, BagWriter
from imftc_bringup.scenario import load

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMOKE = os.path.join(ROOT, 'ros_ws', 'scenarios', 'smoke.yaml')


@pytest.fixture(scope='module')
def smoke_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bag') / 'smoke.mcap'
    assert sim.main(['--scenario', SMOKE, '--observer', 'lo', '--out', str(path), '--quiet']) == 0
    return path


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """tempfile's directory, watched: every test here must leave it empty."""
    d = tmp_path / 'tmp'
    d.mkdir()
    monkeypatch.setattr(tempfile, 'tempdir', str(d))
    yield d
    assert list(d.iterdir()) == []


def test_merge_replace_with_the_same_topic_gives_the_bag_back(smoke_bag, tmp_path, private_tmp):
    out = tmp_path / 'out.mcap'
    n = bagtools.merge_replace(smoke_bag, smoke_bag, out, '/observer/estimate')
    assert n == load(SMOKE).run.n_steps + 1
    assert out.read_bytes() == smoke_bag.read_bytes()


def test_bag_scenario_file_lives_inside_the_with_only(smoke_bag, private_tmp):
    with bagtools.bag_scenario(smoke_bag) as (scn, path):
        assert scn.run.name == 'smoke' and os.path.isfile(path)
        assert open(path).read() == open(SMOKE).read()
    assert not os.path.exists(path)


def test_cli_scenario_writes_into_the_given_directory(smoke_bag, tmp_path, private_tmp, capsys):
    assert bagtools.main(['scenario', str(smoke_bag), str(tmp_path)]) == 0
    path = capsys.readouterr().out.strip()
    assert path == str(tmp_path / 'smoke.yaml') and open(path).read() == open(SMOKE).read()


def test_bag_without_scenario_is_refused(tmp_path, private_tmp, capsys):
    bare = tmp_path / 'bare.mcap'
    with BagWriter(bare, overwrite=True) as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    with pytest.raises(BagError, match='no imftc_scenario metadata'):
        with bagtools.bag_scenario(bare):
            pass
    assert bagtools.main(['scenario', str(bare), str(tmp_path)]) == 2
    assert 'no imftc_scenario metadata' in capsys.readouterr().err
