"""Checkpoints record the core's scalar type and the code version and refuse a file that does not
match (issue 11 item 8): a resume is bit-identical only with the build that wrote it."""
import json

import numpy as np
import pytest

from rheompm import __version__
from rheompm.io.checkpoint import load_checkpoint, save_checkpoint
from rheompm.errors import InputError
from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation

SCENE = dict(domain=dict(size=[0.3, 0.3, 0.3], cells=8), time=dict(end=0.1, fps=20),
             materials=[dict(name="w", model="newtonian", mu=1.0, density=1000.0, sound_speed=10.0)],
             bodies=[dict(shape="box", material="w", center=[0.15, 0.1, 0.15], size=[0.1, 0.1, 0.1])],
             output=dict(preview=False))


def rewritten(tmp_path, saved, drop=(), **changes):
    with np.load(saved) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta.update(changes)
    for key in drop:
        del meta[key]
    out = tmp_path / "edited.npz"
    np.savez_compressed(out, meta=np.array(json.dumps(meta)), **arrays)
    return out


def test_checkpoint_records_scalar_and_version_and_refuses_a_mismatch(tmp_path):
    sim = Simulation.from_scene(scene_from_dict(SCENE))
    sim.advance_frame()
    saved = save_checkpoint(sim, tmp_path / "ck")
    with np.load(saved) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["scalar"] == "float64" and meta["code_version"] == __version__
    fresh = lambda: Simulation(sim.model)  # noqa: E731
    load_checkpoint(fresh(), saved)  # the same build loads
    with pytest.raises(InputError, match=r"holds float32 particle arrays and this rheompm core computes in float64"):
        load_checkpoint(fresh(), rewritten(tmp_path, saved, scalar="float32"))
    with pytest.raises(InputError, match=r"written by rheompm 0\.0\.1-other and this is rheompm .*install rheompm"):
        load_checkpoint(fresh(), rewritten(tmp_path, saved, code_version="0.0.1-other"))
    # A format-4 file (before the record) was written by a double core and loads.
    other = fresh()
    load_checkpoint(other, rewritten(tmp_path, saved, drop=("scalar", "code_version"), format=4))
    np.testing.assert_array_equal(other.particles["x"], sim.particles["x"])
