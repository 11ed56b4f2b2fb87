"""Your own method and env in every command: a plugin module named with --import is recorded in config.json,
and eval, export, --resume, sweep and load_policy in fresh processes import it again."""

import json
import os
import subprocess
import sys

import pytest
from conftest import TINY_RUN, small_flags

from coopac import methods, plugins
from coopac.errors import UserError

PLUGIN = """
import gymnasium as gym
from coopac.methods import Method, register

def target(ctx, p, key):
    q = ctx.target_q(ctx.target_policy(p, ctx.batch["next_obs"]))
    return ctx.consts["scale"] * ctx.batch["reward"] + ctx.batch["discount"] * q[p]

register(Method(name="mine", title="Mine", actors=1, critics=1, wrapped_pairs=2, target=target, actor_delay=1,
                constants={"scale": 1.0}))
if "MinePendulum-v0" not in gym.registry:
    gym.register(id="MinePendulum-v0", entry_point="gymnasium.envs.classic_control.pendulum:PendulumEnv",
                 max_episode_steps=50)
"""
TINY = small_flags(**TINY_RUN)


def test_a_missing_plugin_is_one_line(capsys):
    from coopac.cli import main

    assert main(["train", "--import", "no_such_module_here", "--steps", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["coopac: error: --import no_such_module_here: module not found; is it installed or on PYTHONPATH?"]


@pytest.mark.parametrize(
    "name, code, message",
    [
        ("broken_plugin", "raise RuntimeError('no GPU here\\nsecond line')\n", "raised RuntimeError: no GPU here"),
        ("exiting_plugin", "import sys\nsys.exit(3)\n", "called sys.exit\\(3\\)"),  # must not end coopac silently
    ],
)
def test_a_plugin_that_raises_or_exits_is_one_line(tmp_path, monkeypatch, name, code, message):
    (tmp_path / f"{name}.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(UserError, match=rf"^--import {name}: importing it {message}$"):
        plugins.load([name])


def test_a_registered_method_declares_its_constants(tmp_path, monkeypatch):
    from coopac.methods.constants import resolve

    (tmp_path / "const_plugin.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.load(["const_plugin"])
    m = methods.get("mine")
    assert resolve(m, "Hopper-v5", {"scale": "2.5"}) == {"scale": 2.5}
    with pytest.raises(ValueError, match="has no constant 'lambda'"):
        resolve(m, "Hopper-v5", {"lambda": "1"})


@pytest.mark.slow
def test_plugin_round_trip_in_fresh_processes(tmp_path):
    (tmp_path / "myplug.py").write_text(PLUGIN)
    env = dict(os.environ, PYTHONPATH=str(tmp_path) + os.pathsep + os.environ.get("PYTHONPATH", ""))

    def coopac(*argv, rc=0):
        proc = subprocess.run(
            [sys.executable, "-m", "coopac", *argv], capture_output=True, text=True, cwd=tmp_path, env=env
        )
        assert proc.returncode == rc, (argv, proc.stderr[-2000:])
        return proc.stdout if rc == 0 else proc.stderr

    coopac(
        "train",
        "--import",
        "myplug",
        "--algo",
        "mine",
        "--coop",
        "II",
        "--env",
        "MinePendulum-v0",
        "--method-arg",
        "scale=0.5",
        "--out",
        "runs",
        *TINY,
    )
    seed = tmp_path / "runs" / "MinePendulum-v0" / "mine-II" / "seed0"
    record = json.loads((seed / "config.json").read_text())
    assert record["config"]["imports"] == ["myplug"] and record["method"]["constants"] == {"scale": 0.5}
    # what reads a run imports no module its record names: --import says the module is trusted
    for argv in (["eval", str(seed)], ["export", str(seed), "--out", str(tmp_path / "p.npz")]):
        err = coopac(*argv, rc=2)
        assert err == (
            f"coopac: error: {seed} was made with --import myplug: coopac imports no module a file names (importing "
            "runs its code); if you trust it, pass --import myplug (in Python: import it first)\n"
        )
    out = json.loads(coopac("eval", str(seed), "--import", "myplug", "--episodes", "1", "--json"))
    assert len(out["returns"]) == 1
    coopac("export", str(seed), "--import", "myplug", "--out", str(tmp_path / "p.npz"))
    assert (tmp_path / "p.npz").exists()
    os.remove(seed / "done.json")  # pretend it stopped after its last checkpoint
    coopac("train", "--resume", str(seed), "--no-progress", "--no-tensorboard")
    assert (seed / "done.json").exists()
    coopac(
        "sweep",
        "--import",
        "myplug",
        "--envs",
        "MinePendulum-v0",
        "--algos",
        "mine",
        "--coop",
        "none",
        "--out",
        "sweep",
        *TINY,
    )
    assert (tmp_path / "sweep" / "MinePendulum-v0" / "mine" / "seed0" / "done.json").exists()
    code = (
        f"import numpy as np, coopac, myplug; p = coopac.load_policy({str(seed)!r}); "
        "print(np.asarray(p(np.zeros(3, np.float32))).shape)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 0 and proc.stdout.strip() == "(1,)", proc.stderr[-2000:]
    # the exported file names the plugin: loaded where it is imported, the plugin's env is made from it
    code = (
        f"import gymnasium as gym, coopac, myplug; p = coopac.load_policy({str(tmp_path / 'p.npz')!r}); "
        "env = gym.make(p.env_id); obs, _ = env.reset(seed=0); print(p.info['imports'], p(obs).shape)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 0 and proc.stdout.strip() == "['myplug'] (1,)", proc.stderr[-2000:]
    code = f"import coopac; coopac.load_policy({str(tmp_path / 'p.npz')!r})"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 1 and "was made with --import myplug: coopac imports no module" in proc.stderr


def test_a_name_that_would_share_or_leave_a_run_directory_is_refused():
    """Method and variant names are letters, digits and _: a method "td3-I" would train into Our TD3 (I)'s
    directory, a variant "x-p4" into variant x's with 4 pairs, "../x" outside --out."""
    import dataclasses

    from coopac import coop, methods
    from coopac.methods import td3

    for bad in ("td3-I", "x-p4", "../x", "x/y", "a b", "", "<b>", 3):
        with pytest.raises(ValueError, match="name is letters, digits and _"):
            methods.register(dataclasses.replace(td3.METHOD, name=bad))
        with pytest.raises(ValueError, match="name is letters, digits and _"):
            coop.register(coop.Variant(bad, None))
        assert bad not in methods.available() and bad not in coop.names()


def test_a_plugin_cannot_pass_for_a_built_in_method(tmp_path, monkeypatch):
    """Registering a taken name (td3) is refused, saying so, unless asked for with replace=True; the method's
    runs then record the plugin's module, not coopac's TD3."""
    from coopac.methods import Method, register

    td3 = methods.get("td3")
    fake = Method(name="td3", title="TD3", actors=1, critics=2, wrapped_pairs=2, target=td3.target)
    with pytest.raises(ValueError, match="a method named 'td3' is already registered \\(built in\\)"):
        register(fake)
    assert methods.get("td3") is td3 and methods.module_of("td3") is None
    (tmp_path / "shadow_plugin.py").write_text(
        "from coopac import methods\nfrom coopac.methods import Method, register\n"
        "register(Method(name='shadow', title='Shadow', actors=1, critics=2, wrapped_pairs=2,"
        " target=methods.get('td3').target))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.load(["shadow_plugin"])
    assert methods.module_of("shadow") == "shadow_plugin"
    with pytest.raises(ValueError, match="already registered \\(shadow_plugin\\)"):
        register(Method(name="shadow", title="Shadow", actors=1, critics=2, wrapped_pairs=2, target=td3.target))
    monkeypatch.setitem(methods._REGISTRY, "td3", td3)  # put the built-in back whatever happens below
    monkeypatch.setitem(methods._MODULES, "td3", "")  # undone: the keys removed again
    monkeypatch.setitem(methods._FILES, "td3", None)
    assert register(fake, replace=True) is fake and methods.module_of("td3") == __name__


def test_an_env_a_plugin_replaces_is_recorded_and_reported_as_the_plugins(tmp_path, monkeypatch):
    """A plugin re-registering Pendulum-v1 (other episodes) is recorded with its module in config.json, and
    the report names the env as the plugin's, never as Gymnasium's Pendulum-v1."""
    import gymnasium as gym
    from conftest import small_config

    from coopac import report
    from coopac.train import Trainer

    monkeypatch.setitem(gym.registry, "Pendulum-v1", gym.registry["Pendulum-v1"])  # put back after the test
    monkeypatch.setattr(plugins, "_ENV_MODULES", {})
    (tmp_path / "pendulum_override.py").write_text(
        "import warnings, gymnasium as gym\nwith warnings.catch_warnings():\n    warnings.simplefilter('ignore')\n"
        "    gym.register('Pendulum-v1', entry_point='gymnasium.envs.classic_control.pendulum:PendulumEnv',"
        " max_episode_steps=25)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.load(["pendulum_override"])
    assert plugins.env_origin("Pendulum-v1") == {"module": "pendulum_override", "replaced": True}
    assert plugins.env_origin("CartPole-v1") is None
    cfg = small_config(tmp_path, steps=200, warmup=100, eval_every=100, eval_episodes=1, imports=["pendulum_override"])
    trainer = Trainer(cfg, progress=False, tensorboard=False)
    trainer.run()
    record = json.load(open(os.path.join(trainer.dirs[0], "config.json")))
    assert record["env_origin"] == {"module": "pendulum_override", "replaced": True}
    (run,) = report.scan(str(tmp_path / "runs"))
    assert run.env == "Pendulum-v1 [pendulum_override]"


def test_a_plugin_variant_trains_is_recorded_and_reports_under_its_name(tmp_path, monkeypatch):
    """A module registering a coop variant (coopac.coop.register) makes --coop NAME train with any method;
    config.json records the variant's module, the report names it "Our TD3 (<name>)", and a taken name is
    refused."""
    import numpy as np
    from conftest import small_config

    from coopac import coop, report, rundir
    from coopac.train import Trainer

    monkeypatch.setattr(coop, "_REGISTRY", dict(coop._REGISTRY))  # the registry as it was, after the test
    monkeypatch.setattr(coop, "_MODULES", dict(coop._MODULES))
    with pytest.raises(ValueError, match="a coop variant named 'II' is already registered \\(built in\\)"):
        coop.register(coop.Variant("II", lambda t: t.gap))
    (tmp_path / "half_variant.py").write_text(
        "from coopac.coop import Variant, register\n"
        "register(Variant('half', lambda t: 0.5 * t.gate * t.gap))  # Implementation I at half strength\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "half_variant", raising=False)  # imported fresh below, forgotten after
    cfg = small_config(tmp_path, coop="half", imports=["half_variant"], steps=400, eval_episodes=1)
    trainer = Trainer(cfg, progress=False, tensorboard=False)
    (record,) = trainer.run()
    assert np.isfinite(record["final_return"])
    config = json.load(open(os.path.join(trainer.dirs[0], "config.json")))
    assert config["variant"] == {"name": "half", "module": "half_variant"} and config["config"]["coop"] == "half"
    assert trainer.dirs[0].endswith(os.path.join("Pendulum-v1", "td3-half", "seed0"))
    coop_losses = [float(r["coop_loss"]) for r in rundir.read_csv(os.path.join(trainer.dirs[0], "metrics.csv"))[1:]]
    assert coop_losses and all(x >= 0 for x in coop_losses)
    written = report.make_report(cfg.out, str(tmp_path / "rep"), reps=50)
    assert "Our TD3 (half)" in open(written["seeds.md"]).read()
