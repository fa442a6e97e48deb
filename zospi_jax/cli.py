"""The ``zospi`` command. ``zospi train --help`` lists every config field.

    zospi train                                  # ZOSPI on the maze, CPU, ~1-2 minutes
    zospi train --algo td3 --total-steps 100000  # any Config field as a flag
    zospi train --config-file my.yaml --seed 3   # a YAML/JSON file, flags override it
    zospi train --preset authors --env hopper    # a named preset (zospi presets lists them)
    zospi train --resume runs/RUN --total-steps 96000   # continue a stopped or finished run
    zospi eval runs/RUN --episodes 128           # the saved greedy policy: mean +- std return
    zospi render runs/RUN --out policy.mp4       # a video of it (GIF without ffmpeg)
    zospi compare runs/A runs/B --out cmp.png    # learning curves and a table of returns
    zospi train --env gymnax/Pendulum-v1 --env-kwargs max_torque=1.5   # any registered env
    zospi envs                                   # every registered env with its sizes
    zospi envs --env hopper                      # one env, built to check it

Bad input (an unknown flag or key, a wrong type, an out-of-range value, a missing or
malformed file, an existing run folder, a checkpoint that cannot be resumed) prints one
``zospi: error: ...`` line and exits with status 2, before anything compiles and without
touching any existing run folder. A run stopped by the non-finite guard exits with status 1.
"""

from __future__ import annotations

import argparse
import difflib
import contextlib
import shutil
import sys
from datetime import datetime
from pathlib import Path

USAGE = """usage: zospi COMMAND [options]

commands:
  train    train one agent (zospi train --help for every option)
  presets  list the named presets (zospi train --preset NAME)
  algos    list the registered algorithms and their own settings (--algo-kwargs)
  sweep    train the populations of a sweep file (zospi sweep --help)
  eval     evaluate a run's saved greedy policy (zospi eval --help)
  render   a video of a run's saved greedy policy (zospi render --help)
  compare  learning curves and a table of final and best returns of runs (zospi compare --help)
  envs     list every registered env: observation/action sizes, time limit, source (zospi envs --help)
  bench    what a training config costs here: compile time, step/collect/learn times, steps/s, memory
           (zospi bench --help; every zospi train flag, plus --population N and --against ALGO ...)

every command takes --plugin MODULE_OR_FILE (repeatable): a module that registers your own algorithms
or envs; installed packages declare theirs under the entry-point group zospi_jax
"""

RUN_OPTIONS = """run options (besides the config fields below):
  --preset NAME        a named preset (zospi presets); --config-file and flags override it
  --config-file FILE   YAML or JSON mapping of config fields; flags override it
  --run-dir DIR        the run folder (default: RUNS_ROOT/<env>-<algo>-<timestamp>); must not exist
  --runs-root DIR      where default run folders go (default: runs)
  --resume RUN_DIR     continue RUN_DIR from its newest checkpoint; flags may change only
                       total_steps, checkpoint_every and keep_checkpoints (docs/checkpoints.md)
  --start-over         with --resume: a run folder that holds no checkpoint yet trains its
                       saved config from step 0 (without it, that is an error)
  --overwrite          delete an existing run folder given by --run-dir and start afresh
  --plugin MODULE      import a module (or a .py file) that registers algorithms or envs first;
                       any command takes it, and a run folder remembers it (docs/design.md)
  --no-progress        no progress bar
  --no-tensorboard     no TensorBoard event files in the run folder

the algorithm's own settings (zospi algos lists them): --algo-kwargs NAME=VALUE ..., or each
by name like a field (--n-global 10, --zo-mask, --no-clip-candidates)
"""


@contextlib.contextmanager
def _notes():
    """Library warnings (an env object rebuilt from its import path, a layer's dropped settings)
    printed as ``zospi: note:`` lines."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        try:
            yield
        finally:
            for warning in caught:
                if issubclass(warning.category, UserWarning):
                    print(f"zospi: note: {warning.message}", file=sys.stderr)


def _error(message: str) -> int:
    print(f"zospi: error: {message}", file=sys.stderr)
    return 2


def tyro_error_line(text: str) -> str:
    """The message of an error box that tyro printed (drawn in Unicode or ASCII), as one line:
    its first section (wrapped lines joined), and the flags it suggests as "did you mean"."""
    sections: list[list[str]] = [[]]
    borders = 0
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if line[0] in "╭╰+" and line[-1] in "╮╯+":  # the top border (with the title), then the bottom
            borders += 1
            if borders == 2:
                break
            continue
        if line[0] in "│|":
            line = line[1:]
        if line and line[-1] in "│|":
            line = line[:-1]
        line = line.strip()
        if set(line) <= set("─-━"):
            if sections[-1]:
                sections.append([])
            continue
        sections[-1].append(line)
    sections = [section for section in sections if section and not section[0].startswith("For full helptext")]
    if not borders and len(sections) > 1 and len(sections[0]) == 1:
        sections = sections[1:]  # drawn without a frame: the title is a section of its own
    if not sections:
        return text.strip().splitlines()[-1] if text.strip() else "invalid arguments"
    message = " ".join(sections[0])
    for prefix in ("Error parsing Config: ", "Error parsing "):
        if message.startswith(prefix):
            message = message[len(prefix):]
            break
    if message.startswith("Unrecognized options: "):
        message = "unrecognized option(s) " + message[len("Unrecognized options: "):]
    suggested = [words.split()[0] for section in sections[1:] if section[0].startswith("Perhaps you meant")
                 for words in section[1:] if words.startswith("--")]
    if suggested:
        message += f" (did you mean {' or '.join(dict.fromkeys(suggested))}?)"
    return message


def parse_config(args: list[str], default, prog: str, description: str):
    """``tyro.cli(Config, ...)`` whose errors are one ``ConfigError`` line instead of tyro's box
    (``--help`` still prints its help and exits)."""
    from zospi_jax.config import Config

    return parse_one_line(Config, args, default=default, prog=prog, description=description)


def parse_one_line(kind, args: list[str], **tyro_kwargs):
    """``tyro.cli(kind, args=args, ...)``, its errors one ``ConfigError`` line (``tyro_error_line``)."""
    import contextlib
    import io

    import tyro

    from zospi_jax.config import ConfigError

    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(kind, args=args, **tyro_kwargs)
    except SystemExit as exit_:
        if exit_.code in (0, None):
            sys.stderr.write(captured.getvalue())
            raise
        raise ConfigError(tyro_error_line(captured.getvalue())) from None


def return_text(value: float) -> str:
    """A return as the final line prints it: one decimal from 100 on, else four significant
    digits (a probe's 0.988 stays 0.988, not 1.0)."""
    return f"{value:.1f}" if abs(value) >= 100 else f"{value:.4g}"


def _new_run_dir(root: Path, env: str, algo: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    candidate = root / f"{env}-{algo}-{stamp}"
    n = 1
    while candidate.exists():
        n += 1
        candidate = root / f"{env}-{algo}-{stamp}-{n}"
    return candidate


def _setting_flags(argv: list[str]) -> tuple[list[str], dict]:
    """Takes the algorithms' settings out of ``argv``, given by name (``--n-global 10``,
    ``--n-global=10``, ``--zo-mask``, ``--no-zo-mask``) or as ``--algo-kwargs NAME=VALUE ...``:
    what tyro should parse, and the settings by name (for ``Config.merged``, which puts them into
    ``algo_kwargs`` over the preset's and the file's, entry by entry)."""
    import dataclasses
    import typing

    from zospi_jax.algos import algorithm_names, get_algorithm
    from zospi_jax.config import Config, ConfigError, settings_mapping, parse_setting_value

    kinds: dict[str, object] = {}
    for name in algorithm_names():
        algorithm = get_algorithm(name)
        if algorithm.settings is not None:
            hints = typing.get_type_hints(algorithm.settings)
            kinds.update(hints)
            kinds.update({old: hints[new[0]] for old, new in algorithm.older_settings.items()})  # --policy-delay
    fields = {f.name for f in dataclasses.fields(Config)}
    rest, found, i = [], {}, 0
    while i < len(argv):
        token = argv[i]
        if token == "--":
            rest.extend(argv[i:])
            break
        if token == "--algo-kwargs" or token.startswith("--algo-kwargs="):  # merged with the preset's, the file's
            words = [token.partition("=")[2]] if "=" in token else []
            while i + 1 < len(argv) and not argv[i + 1].startswith("--") and "=" not in token:
                words.append(argv[i + 1])
                i += 1
            found.update(settings_mapping(words))
            i += 1
            continue
        key, eq, text = token[2:].partition("=") if token.startswith("--") else ("", "", "")
        name = key.replace("-", "_")
        if name.startswith("no_") and kinds.get(name[3:]) is bool and not eq and name[3:] not in fields:
            found[name[3:]] = False
        elif name in kinds and name not in fields:
            if eq:
                found[name] = parse_setting_value(text)
            elif kinds[name] is bool:
                found[name] = True
            elif i + 1 < len(argv):
                found[name] = parse_setting_value(argv[i + 1])
                i += 1
            else:
                raise ConfigError(f"--{key} needs a value")
        else:
            rest.append(token)
        i += 1
    return rest, found


def _peek_algo(argv: list[str]) -> str | None:
    """The value of ``--algo`` in ``argv`` (left there for the parser), or None."""
    for i, token in enumerate(argv):
        if token == "--":
            break
        if token.startswith("--algo="):
            return token.partition("=")[2]
        if token == "--algo" and i + 1 < len(argv):
            return argv[i + 1]
    return None


def _layered_config(preset: str | None, config_file: str | None, argv: list[str]):
    """The config of a preset, then a config file, then (for the algorithm) ``--algo`` in
    ``argv``: the Config the flags are parsed over. A layer's settings that the final algorithm
    does not declare (a preset written for ZOSPI run with ``--algo td3``) are dropped with one
    ``zospi: note:`` line; given explicitly (a flag, or the file of the same algorithm), they are
    an error (``Config``)."""
    from zospi_jax.algos import DEFAULT_ALGORITHM
    from zospi_jax.config import Config, layer_for, merge_layers, preset_values, read_config_file

    preset_layer = preset_values(preset) if preset else {}
    file_layer = read_config_file(config_file) if config_file else {}
    flag_algo = _peek_algo(argv)
    algo = flag_algo or file_layer.get("algo") or preset_layer.get("algo") or DEFAULT_ALGORITHM

    def without_foreign(layer: dict, name: str) -> dict:
        kept, note = layer_for(layer, algo, name)
        if note:
            print(f"zospi: note: {note}", file=sys.stderr)
        return kept

    if preset_layer:
        preset_layer = without_foreign(preset_layer, f"preset {preset}")
    if file_layer and flag_algo and file_layer.get("algo", DEFAULT_ALGORITHM) != flag_algo:
        file_layer = without_foreign(file_layer, f"config file {config_file}")
    return Config.from_dict(merge_layers(preset_layer, file_layer, {"algo": flag_algo} if flag_algo else {}))


def _train(argv: list[str]) -> int:
    import tyro

    from zospi_jax.config import ConfigError, check_budget, check_env

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset")
    pre.add_argument("--config-file")
    pre.add_argument("--run-dir")
    pre.add_argument("--runs-root", default="runs")
    pre.add_argument("--no-progress", action="store_true")
    pre.add_argument("--no-tensorboard", action="store_true")
    pre.add_argument("--resume")
    pre.add_argument("--overwrite", action="store_true")
    pre.add_argument("--start-over", action="store_true")
    opts, rest = pre.parse_known_args(argv)
    if opts.start_over and not opts.resume:
        return _error("--start-over goes with --resume RUN_DIR (a new run starts from step 0 anyway)")
    if opts.resume and (opts.run_dir or opts.config_file or opts.preset or opts.overwrite):
        return _error("--resume continues RUN_DIR with its saved config: it takes no --run-dir, "
                      "--preset, --config-file or --overwrite (change total_steps, checkpoint_every or "
                      "keep_checkpoints with flags)")

    from zospi_jax.storage.checkpointing import CheckpointError, run_config

    try:
        if opts.resume:
            _load_recorded(opts.resume)
            base = run_config(Path(opts.resume))
            flag_algo = _peek_algo(rest)
            if flag_algo:  # parsed, so that the resume check below names what changed
                base = base.replace(algo=flag_algo)
        else:
            base = _layered_config(opts.preset, opts.config_file, rest)  # preset < config file < flags
        rest, settings = _setting_flags(rest)
        config = parse_config(rest, base, "zospi train", f"Train one agent.\n\n{RUN_OPTIONS}")
        config = config.merged(settings) if settings else config
        check_budget(config)
        check_env(config)
    except (ConfigError, CheckpointError, ImportError) as err:
        return _error(str(err))
    if opts.resume:
        run_dir = Path(opts.resume)
        from zospi_jax.storage.checkpointing import all_steps, no_checkpoint_error

        if not opts.start_over and not all_steps(run_dir):
            return _error(str(no_checkpoint_error(run_dir)))
    else:
        label = config.env.replace("/", "-")  # gymnax/Pendulum-v1 -> one folder, not two
        run_dir = Path(opts.run_dir) if opts.run_dir else _new_run_dir(Path(opts.runs_root), label, config.algo)
        if run_dir.exists() and not opts.overwrite:
            return _error(f"run folder {str(run_dir)!r} already exists; choose another --run-dir, "
                          "or pass --resume or --overwrite")
        if run_dir.exists():
            if not run_dir.is_dir() or (any(run_dir.iterdir()) and not (run_dir / "config.json").is_file()):
                return _error(f"--overwrite refuses to delete {str(run_dir)!r}: it is not a zospi run folder")
            shutil.rmtree(run_dir)

    from zospi_jax.core.guards import NonFiniteError
    from zospi_jax.run.driver import RunWriteError
    from zospi_jax.run.runner import train

    verb = "resuming" if opts.resume else "training"

    def announce() -> None:  # once the program traced and a resume was accepted
        print(f"zospi: {verb} {config.algo} on {config.env} for {config.total_steps} steps -> {run_dir}",
              file=sys.stderr)

    try:
        result = train(config, run_dir=None if opts.resume else run_dir, progress=not opts.no_progress,
                       resume_from=run_dir if opts.resume else None, tensorboard=not opts.no_tensorboard,
                       start_over=opts.start_over, on_ready=announce)
    except (CheckpointError, ConfigError) as err:  # ConfigError: the env refused its settings
        return _error(str(err))
    except (NonFiniteError, RunWriteError) as err:
        print(f"zospi: error: {err}", file=sys.stderr)
        return 1
    s = result.summary
    line = f"final eval return {return_text(s['final_eval_return'])} after {s['env_steps']} steps in {s['wall_time_s']:.0f} s"
    notes = [f"optimal {s['optimal_return']:.1f}"] if "optimal_return" in s else []
    notes += [s["score_text"]] if "score_text" in s else []
    if notes:
        line += f" ({'; '.join(notes)})"
    print(line)
    print(f"run folder: {run_dir}")
    return 0


BENCH_OPTIONS = """bench options (besides the config fields below, as zospi train takes them):
  --preset NAME, --config-file FILE   as zospi train
  --population N       members vmapped in one call (default 1)
  --against ALGO ...   the same config with other algorithms, side by side (ratios to the first)
  --iterations N       vectorised iterations per timed call (default 20)
  --repeats N          timed calls per part, best counts (default 2)
  --tpu TPU            compile for a TPU here instead of timing this machine: a generation (v4, v5e,
                       v5p, v6e: one chip) or a slice (v5e:2x4); prints XLA's estimates (needs libtpu:
                       pip install 'zospi-jax[tpu]')
  --out FILE           the report as JSON, with its provenance
  --no-progress        no progress lines
"""


def _bench(argv: list[str]) -> int:
    import json

    import tyro

    from zospi_jax.algos import algorithm_names
    from zospi_jax.config import ConfigError, check_env

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset")
    pre.add_argument("--config-file")
    pre.add_argument("--population", type=int, default=1)
    pre.add_argument("--against", nargs="+", default=[])
    pre.add_argument("--iterations", type=int, default=20)
    pre.add_argument("--repeats", type=int, default=2)
    pre.add_argument("--out")
    pre.add_argument("--tpu")
    pre.add_argument("--no-progress", action="store_true")
    opts, rest = pre.parse_known_args(argv)
    for name in ("population", "iterations", "repeats"):
        if getattr(opts, name) < 1:
            return _error(f"--{name} must be >= 1, got {getattr(opts, name)}")
    unknown = [a for a in opts.against if a not in algorithm_names()]
    if unknown:
        return _error(f"--against: unknown algorithm {unknown[0]!r}; registered: {', '.join(algorithm_names())}")
    if opts.out and not Path(opts.out).resolve().parent.is_dir():
        return _error(f"--out {opts.out!r}: its folder does not exist")
    try:
        base = _layered_config(opts.preset, opts.config_file, rest)  # preset < config file < flags
        rest, settings = _setting_flags(rest)
        config = parse_config(rest, base, "zospi bench",
                              f"Measure what training a config costs on this machine.\n\n{BENCH_OPTIONS}")
        config = config.merged(settings) if settings else config
        check_env(config)
        for algo in opts.against:  # every variant checked before anything compiles
            config.replace(algo=algo)
    except ConfigError as err:
        return _error(str(err))
    if opts.tpu:
        from zospi_jax.run.tpu import TpuError, resolve

        try:
            resolve(opts.tpu)  # libtpu and the topology, before anything compiles
        except TpuError as err:
            return _error(f"--tpu: {err}")

    from zospi_jax.run.bench import bench
    from zospi_jax.storage.provenance import provenance

    def say(line: str) -> None:
        if not opts.no_progress:
            print(f"zospi bench: {line}", file=sys.stderr, flush=True)

    say(f"{config.algo} on {config.env}, {config.num_envs} envs, population {opts.population}")
    try:
        report = bench(config, population=opts.population, against=opts.against, iterations=opts.iterations,
                       repeats=opts.repeats, say=say, tpu=opts.tpu)
    except ConfigError as err:  # the env refused its settings
        return _error(str(err))
    if opts.out:
        from zospi_jax.storage.provenance import tpu_versions

        record = {**report.to_dict(), "provenance": provenance(**({"tpu_compiler": tpu_versions()} if opts.tpu else {}))}
        Path(opts.out).write_text(json.dumps(record, indent=2, default=str))
        say(f"wrote {opts.out}")
    print(report.table(), end="")
    return 0


class _CommandParser(argparse.ArgumentParser):
    """argparse for the smaller commands (eval, render, compare, envs), its errors one
    ``zospi: error:`` line as every other error of the CLI (argparse's own are the usage, then the
    error), with "did you mean" for an option it does not know."""

    def error(self, message: str):
        options = [o for action in self._actions for o in action.option_strings if o.startswith("--")]
        unknown = ([a.split("=", 1)[0] for a in message.partition(": ")[2].split() if a.startswith("--")]
                   if message.startswith("unrecognized arguments") else [])
        close = difflib.get_close_matches(unknown[0], options, n=1) if unknown else []
        hint = f" (did you mean {close[0]}?)" if close else ""
        sys.stderr.write(f"zospi: error: {self.prog}: {message}{hint} ({self.prog} --help)\n")
        sys.exit(2)


def _policy_parser(prog: str, description: str) -> argparse.ArgumentParser:
    parser = _CommandParser(prog=prog, description=description)
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder or a saved policy folder")
    parser.add_argument("--checkpoint", type=int, default=None, metavar="STEP",
                        help="the policy saved at this env step (default: the newest)")
    parser.add_argument("--member", type=int, default=None, help="the member of a saved population")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes' resets")
    return parser


def _eval(argv: list[str]) -> int:
    parser = _policy_parser("zospi eval", "Greedy episodes of a saved policy; prints mean +- std of the return "
                                          "and episode length and writes eval.json.")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--env", default=None, help="a registered env of the same observation and action sizes "
                                                    "(default: the run's)")
    parser.add_argument("--out", default=None, help="the JSON file (default: RUN_DIR/eval.json)")
    opts = parser.parse_args(argv)
    from zospi_jax.analysis.evaluate_saved import evaluate_saved
    from zospi_jax.storage.policy import PolicyError

    try:
        _load_recorded(opts.run_dir)
        with _notes():
            r = evaluate_saved(opts.run_dir, episodes=opts.episodes, seed=opts.seed, step=opts.checkpoint,
                               member=opts.member, env=opts.env, out=opts.out)
    except (PolicyError, ImportError) as err:
        return _error(str(err))
    at = f" at {r['env_steps']} steps" if r["env_steps"] is not None else ""
    print(f"{r['env']}: return {r['return_mean']:.2f} +- {r['return_std']:.2f}, episode length "
          f"{r['length_mean']:.1f} +- {r['length_std']:.1f} over {r['episodes']} episodes (policy{at})")
    print(f"wrote {opts.out or Path(opts.run_dir) / 'eval.json'}")
    return 0


def _render(argv: list[str]) -> int:
    parser = _policy_parser("zospi render", "A video of a saved greedy policy: MP4 where ffmpeg is present, "
                                            "else GIF. Brax tasks are drawn by MuJoCo (headless: EGL); the maze "
                                            "as trajectories from a grid of starts.")
    parser.add_argument("--out", required=True, help="the video file (.mp4, or .gif)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="Brax: episodes one after another (default 1); maze: starts on a grid (default 64)")
    parser.add_argument("--steps", type=int, default=None, help="steps per episode (default: the episode length)")
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=360)
    opts = parser.parse_args(argv)
    from zospi_jax.storage.policy import PolicyError
    from zospi_jax.analysis.render import RenderError, render_policy

    try:
        _load_recorded(opts.run_dir)
        with _notes():
            out = render_policy(opts.run_dir, opts.out, episodes=opts.episodes, steps=opts.steps,
                                step=opts.checkpoint, member=opts.member, seed=opts.seed, width=opts.width,
                                height=opts.height)
    except (PolicyError, RenderError, ImportError) as err:
        return _error(str(err))
    print(f"wrote {out}")
    return 0


def _compare(argv: list[str]) -> int:
    parser = _CommandParser(prog="zospi compare", description=(
        "Learning curves of runs and sweep members in one figure (mean over seeds, shaded between the lowest "
        "and highest seed) and a markdown table of final and best returns, written beside it as .md."))
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run folders or sweep results folders")
    parser.add_argument("--out", default="compare.png", help="the figure (.png, .pdf or .svg; default compare.png)")
    parser.add_argument("--metric", default="eval_return",
                        help="the metrics.csv column to draw (default eval_return; e.g. zo_from_global, q_gap, alpha)")
    opts = parser.parse_args(argv)
    from zospi_jax.analysis.compare import CompareError, compare

    try:
        _load_recorded(*opts.runs)
        figure, table_file, text = compare(opts.runs, opts.out, opts.metric)
    except (CompareError, ImportError) as err:
        return _error(str(err))
    print(text, end="")
    print(f"wrote {figure} and {table_file}")
    return 0


def _presets(argv: list[str]) -> int:
    if argv:
        return _error(f"zospi presets takes no arguments, got {' '.join(argv)}")
    from zospi_jax.presets import load_preset, preset_names

    names = preset_names()
    width = max(map(len, names))
    for name in names:
        print(f"{name:<{width}}  {load_preset(name).description}")
    return 0


def _algos(argv: list[str]) -> int:
    if argv:
        return _error(f"zospi algos takes no arguments, got {' '.join(argv)}")
    import dataclasses
    import typing

    from zospi_jax.algos import algorithm_names, get_algorithm

    names = algorithm_names()
    width = max(map(len, names))
    print("each algorithm's own settings: --algo-kwargs NAME=VALUE, or --NAME VALUE (a YAML key NAME)")
    for name in names:
        algorithm = get_algorithm(name)
        print(f"{name:<{width}}  {algorithm.summary}")
        hints = typing.get_type_hints(algorithm.settings) if algorithm.settings else {}
        for f in dataclasses.fields(algorithm.settings) if algorithm.settings else ():
            hint = hints[f.name]
            kind = "|".join(map(str, typing.get_args(hint))) if typing.get_origin(hint) is typing.Literal else hint.__name__
            traced = ", traced" if f.name in algorithm.traced else ""
            print(f"{'':<{width}}    {f.name}={f.default}  ({kind}{traced})")
        if algorithm.diagnostics:
            print(f"{'':<{width}}    diagnostics (metrics.csv columns): {', '.join(algorithm.diagnostics)}")
    return 0


def _envs(argv: list[str]) -> int:
    """Prints one row per registered env. Its sizes are the facts its registration declares
    (``envs.EnvFacts``: nothing is built); an env given with ``--env`` is built and its reset
    traced (``jax.eval_shape``, nothing compiled), as is a registered env that declares none."""
    parser = _CommandParser(prog="zospi envs", description=(
        "Lists every registered env (envs.register_env adds your own): observation and action sizes, time "
        "limit and action box with its default settings, and its source."))
    parser.add_argument("--env", action="append", default=None, metavar="NAME",
                        help="only this env (repeatable), built to check it and to trace its sizes")
    opts = parser.parse_args(argv)
    from zospi_jax.envs import EnvError, describe, env_names

    try:
        rows = [describe(name, build=True) for name in opts.env] if opts.env else [describe(n) for n in env_names()]
    except EnvError as err:
        return _error(str(err))
    width = max(len(r["name"]) for r in rows)
    print(f"{'name':<{width}}  {'obs':>4}  {'act':>3}  {'limit':>5}  {'action box':<22}  source")
    for r in rows:
        box = f"[{_bound_text(r['action_low'])}, {_bound_text(r['action_high'])}]"
        print(f"{r['name']:<{width}}  {r['observation_size']:>4}  {r['action_size']:>3}  {r['episode_length']:>5}  "
              f"{box:<22}  {r['source']}")
    return 0


def _bound_text(bound) -> str:
    return f"{bound:g}" if isinstance(bound, float) else "(" + ", ".join(f"{b:g}" for b in bound) + ")"


def _load_plugins(argv: list[str]) -> list[str]:
    """Imports the installed packages' plug-ins (entry-point group ``zospi_jax``) and each
    ``--plugin MODULE_OR_FILE`` of ``argv``; returns ``argv`` without those flags."""
    from zospi_jax import plugins

    rest, wanted, i = [], [], 0
    while i < len(argv):
        token = argv[i]
        if token == "--":
            rest.extend(argv[i:])
            break
        if token == "--plugin":
            if i + 1 >= len(argv):
                raise plugins.PluginError("--plugin needs a module name or a .py file")
            wanted.append(argv[i + 1])
            i += 2
            continue
        if token.startswith("--plugin="):
            wanted.append(token.partition("=")[2])
        else:
            rest.append(token)
        i += 1
    plugins.load_entry_points()
    for spec in wanted:
        plugins.load(spec)
    return rest


def _load_recorded(*paths: str) -> None:
    """The plug-ins that trained the runs at ``paths``, imported again (``plugins.load_recorded``)."""
    from zospi_jax import plugins

    for path in paths:
        plugins.load_recorded(path)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, end="")
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    try:
        rest = _load_plugins(rest)
    except ImportError as err:  # plugins.PluginError
        return _error(str(err))
    if command == "train":
        return _train(rest)
    if command == "presets":
        return _presets(rest)
    if command == "envs":
        return _envs(rest)
    if command == "algos":
        return _algos(rest)
    if command == "bench":
        return _bench(rest)
    if command == "sweep":
        from zospi_jax.config import ConfigError
        from zospi_jax.run import sweep

        try:
            args = parse_one_line(sweep.SweepArgs, rest, prog="zospi sweep", description=sweep.__doc__)
        except ConfigError as err:
            return _error(str(err))
        return sweep.main(args)
    commands = {"eval": _eval, "render": _render, "compare": _compare}
    if command in commands:
        return commands[command](rest)
    return _error(f"unknown command {command!r}; commands: train, presets, algos, sweep, envs, eval, render, compare, bench")


if __name__ == "__main__":
    sys.exit(main())
