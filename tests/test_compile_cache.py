"""Compiled updates stored on disk (lrgp_torchrl.utils.compile_cache): a later agent loads them,
they compute what the ordinary compiled path computes, and every failure falls back to it."""
import os

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import pytest
import torch
from torchrl.data import Categorical

from lrgp_torchrl.modules import fused, make_agent
from lrgp_torchrl.utils import compile_cache
from test_fused import GOAL, GRID_GOALS, OBS, SMALL, batch_for

COMPILE = {"fullgraph": True, "dynamic": False}


def _affine(x, w, k: float):
    """A pure function of tensors and a plain value, as the cache requires."""
    return (x @ w).mul(k).add(1.0)


def test_a_stored_function_is_loaded_keyed_and_rebuilt_when_unreadable(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path))
    x, w = torch.randn(4, 3), torch.randn(3, 2)
    with caplog.at_level("INFO", logger=compile_cache.__name__):
        built = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))
    # a build says so at INFO (train.py shows it: a pause before the first update, once per machine)
    assert "compiling _affine with torch.compile" in caplog.text and str(tmp_path) in caplog.text
    caplog.clear()
    (path,) = tmp_path.glob("_affine-*.bin")
    with caplog.at_level("DEBUG", logger=compile_cache.__name__):
        loaded = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))
    assert "compile cache: loaded" in caplog.text and "compiling" not in caplog.text  # a load is silent at INFO
    assert torch.equal(loaded(x, w, 2.0), built(x, w, 2.0))
    torch.testing.assert_close(loaded(x, w, 2.0), _affine(x, w, 2.0))
    with pytest.raises(RuntimeError):  # its guards still check the inputs
        loaded(torch.randn(5, 3), w, 2.0)
    compile_cache.load_or_build(_affine, COMPILE, (x, w, 3.0))  # another plain value: another file
    assert len(list(tmp_path.glob("_affine-*.bin"))) == 2
    path.write_bytes(b"not a compiled function")  # a broken file is built anew
    again = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))
    torch.testing.assert_close(again(x, w, 2.0), _affine(x, w, 2.0))
    assert path.read_bytes() != b"not a compiled function"


def test_each_torch_thread_count_has_its_own_stored_function(tmp_path, monkeypatch):
    """The compiled function's guards check torch's thread count: one stored at 2 threads refused
    every call at 1, so a run with another thread count traced its updates again at every start."""
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path))
    x, w = torch.randn(4, 3), torch.randn(3, 2)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        at2 = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))
        torch.set_num_threads(1)
        with pytest.raises(RuntimeError):  # what the key guards against: the 2-thread function refuses
            at2(x, w, 2.0)
        at1 = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))  # a file of its own, built
        assert len(list(tmp_path.glob("_affine-*.bin"))) == 2
        torch.testing.assert_close(at1(x, w, 2.0), _affine(x, w, 2.0))
        loaded1 = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))  # later: loaded, and it runs
        torch.testing.assert_close(loaded1(x, w, 2.0), _affine(x, w, 2.0))
        torch.set_num_threads(2)
        loaded2 = compile_cache.load_or_build(_affine, COMPILE, (x, w, 2.0))
        torch.testing.assert_close(loaded2(x, w, 2.0), _affine(x, w, 2.0))
        assert len(list(tmp_path.glob("_affine-*.bin"))) == 2
    finally:
        torch.set_num_threads(before)


def test_the_cache_can_be_switched_off_and_refuses_what_it_cannot_key(monkeypatch):
    monkeypatch.setenv(compile_cache.ENV, "0")
    assert compile_cache.cache_dir() is None
    assert compile_cache.load_or_build(_affine, COMPILE, (torch.zeros(1, 1), torch.zeros(1, 1), 1.0)) is None
    monkeypatch.delenv(compile_cache.ENV)
    assert compile_cache.cache_dir().name == "lrgp_torchrl_aot"
    with pytest.raises(TypeError, match="cannot key"):
        compile_cache.signature({"a": 1})


@pytest.mark.parametrize("algo,action_spec", [("ddqn", Categorical(3)), ("sac", GRID_GOALS)], ids=["ddqn", "sac"])
def test_a_stored_update_trains_exactly_as_the_ordinary_compiled_one(algo, action_spec, tmp_path, monkeypatch, caplog):
    """Agents that build, then load, the stored update, one compiled as usual (cache off), one
    compiled with inductor's Python wrapper instead of the default C++ one (cache off), one eager."""
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path))
    caplog.set_level("DEBUG", logger=compile_cache.__name__)
    assert fused.FUSED_INDUCTOR_OPTIONS == {"cpp_wrapper": True}
    python_wrapper = {"options": {"cpp_wrapper": False}}
    agents = []
    for compile in (True, True, "off", python_wrapper, False):
        if compile == "off":
            monkeypatch.setenv(compile_cache.ENV, "0")
        torch.manual_seed(0)
        agents.append(make_agent(algo, OBS, GOAL, action_spec, hidden=SMALL, gamma=0.95,
                                 compile=True if compile == "off" else compile))
        for step in range(5):
            torch.manual_seed(step)
            agents[-1].update(batch_for(action_spec, seed=step, all_terminal=step % 2 == 1))
    # both call signatures (mixed and all-terminal batches) were stored by the first agent
    assert len(list(tmp_path.glob(f"_{algo}_compute-*.bin"))) == 2
    messages = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("compile cache: stored") for m in messages) == 2
    assert sum(m.startswith("compile cache: loaded") for m in messages) == 2  # by the second agent
    states = [a.state_dict() for a in agents]
    for key, value in states[0].items():
        if isinstance(value, torch.Tensor):
            for other in states[1:4]:  # stored, loaded, unstored, Python wrapper: the same kernels
                assert torch.equal(value, other[key]), key
            torch.testing.assert_close(value, states[4][key], rtol=1e-4, atol=1e-5, msg=key)


def test_a_stored_function_whose_guards_refuse_a_call_falls_back_to_the_ordinary_compile(monkeypatch):
    def refusing(*args):
        raise RuntimeError("GuardManager check failed")

    monkeypatch.setattr(compile_cache, "load_or_build", lambda fn, kwargs, args: refusing)
    wrapper = fused._CompiledOrEager(_affine, store=True, **COMPILE)
    x, w = torch.randn(4, 3), torch.randn(3, 2)
    torch.testing.assert_close(wrapper(x, w, 2.0), _affine(x, w, 2.0))
    assert list(wrapper._stored.values()) == [None]  # not tried again for that signature
    torch.testing.assert_close(wrapper(x, w, 2.0), _affine(x, w, 2.0))


def test_the_vector_isa_probe_is_remembered_per_compiler_and_cpu(tmp_path):
    """Inductor's vector-ISA probe (0.45 s of each process's start-up) runs once per CPU flags,
    compiler binary and torch build: a later process trusts the flags (``cpp.vec_isa_ok``) only
    where a probe with the same key found every ISA the flags report buildable."""
    from torch._inductor import config, cpp_builder, cpu_vec_isa

    if compile_cache._isa_key() is None:
        pytest.skip("no C++ compiler, or not x86-64 Linux: the probe is not remembered there")
    with config.patch({"cpp.vec_isa_ok": None}):  # (restored on exit, whatever the test sets)
        verdict = compile_cache._trust_probed_vec_isa(tmp_path)
        assert verdict is not None and config.cpp.vec_isa_ok is None and not verdict.exists()
        with pytest.MonkeyPatch.context() as mp:  # a probe that rejected an ISA the flags report
            mp.setattr(cpu_vec_isa, "valid_vec_isa_list", lambda: [])
            compile_cache._remember_vec_isa(verdict)
        assert not verdict.exists()
        probed = [str(isa) for isa in cpu_vec_isa.valid_vec_isa_list()]
        compile_cache._remember_vec_isa(verdict)
        assert verdict.exists() == (probed == compile_cache._flag_isas(cpu_vec_isa))
        if not verdict.exists():
            pytest.skip(f"this machine's probe rejected an ISA its flags report ({probed})")
        assert verdict.read_text() == ",".join(probed)
        assert compile_cache._trust_probed_vec_isa(tmp_path) is None and config.cpp.vec_isa_ok is True
    with config.patch({"cpp.vec_isa_ok": None}), pytest.MonkeyPatch.context() as mp:
        # another compiler binary: another key, and the probe runs again
        other = tmp_path / "g++"
        other.write_text("#!/bin/sh\n")
        other.chmod(0o755)
        mp.setattr(cpp_builder, "get_cpp_compiler", lambda: str(other))
        assert compile_cache._trust_probed_vec_isa(tmp_path) is not None and config.cpp.vec_isa_ok is None
    with config.patch({"cpp.vec_isa_ok": False}):  # the user's own choice (TORCHINDUCTOR_VEC_ISA_OK) stays
        assert compile_cache._trust_probed_vec_isa(tmp_path) is None and config.cpp.vec_isa_ok is False
