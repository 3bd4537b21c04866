"""``railmr damper ...``: loops, rig-data, identify, train-anfis, estimator (registered by
:mod:`railmr_bringup.cli`). The heavy libraries (matplotlib, scipy.optimize, torch) are imported by
the functions that use them, so ``railmr --help`` stays fast."""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from tqdm import tqdm

from railmr_damper.anfis_data import force_tracking, make_training_data
from railmr_damper.anfis_train import train_anfis
from railmr_damper.identification import evaluate, identify, params_yaml
from railmr_damper.reports import anfis_figures, estimator_report, loops
from railmr_damper.rig_data import load_rig_data, synthetic_rig_tests, write_rig_folder
from railmr_loop.anfis_loop import (
    envelope_trained_on,
    envelope_training_data,
    envelope_training_rates,
    loop_training_data,
)
from railmr_loop.anfis_loop import trained_on as loop_trained_on
from railmr_loop.components import controller_damper_model
from railmr_loop.params import load_params


def register(subparsers) -> None:
    p = subparsers.add_parser("damper", help="MR damper: forward model loops, identification, ANFIS inverse")
    sub = p.add_subparsers(dest="damper_command", metavar="DAMPER_COMMAND")
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])

    q = sub.add_parser("loops", help="force-displacement / force-velocity loops 0-1.2 A (Fig 7) + peak forces")
    q.add_argument("--out", required=True, help="output folder (damper_loops.png, damper_peak_forces.md)")
    q.add_argument("--json", help="write peak_force_n per test and current to this JSON file")
    q.add_argument("--params", help="parameter file (default: the shipped railmr.yaml)")
    q.set_defaults(func=cmd_loops)

    q = sub.add_parser("rig-data", help="synthetic rig data (the paper's 42 sine tests) as CSV files")
    q.add_argument("--out", required=True, help="output folder")
    q.add_argument("--params", help="parameter file (default: the shipped railmr.yaml)")
    q.add_argument("--force-noise", type=float, default=0.02, help="force noise, fraction of the force RMS")
    q.add_argument("--displacement-noise-m", type=float, default=1e-5)
    q.add_argument("--rate-hz", type=float, default=1000.0)
    q.add_argument("--seed", type=int, default=0)
    q.set_defaults(func=cmd_rig_data)

    q = sub.add_parser("identify", help="fit the 10 Bouc-Wen parameters to rig CSV data (eqs 24-26)")
    q.add_argument("data", help="a rig CSV file or a folder of them")
    q.add_argument("--out", required=True, help="write the identified damper section (ROS 2 params YAML)")
    q.add_argument("--json", help="write E_t per test to this JSON file")
    q.add_argument("--params", help="parameter file supplying current limits (default: shipped)")
    q.add_argument("--maxiter", type=int, default=150, help="differential-evolution generations")
    q.add_argument("--popsize", type=int, default=8)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--points-per-cycle", type=int, default=256)
    q.set_defaults(func=cmd_identify)

    q = sub.add_parser("train-anfis", help="train the ANFIS inverse model (section 3.2) with PyTorch")
    q.add_argument("--out", required=True, help="model file (.npz)")
    q.add_argument("--json", help="write the validation metrics to this JSON file")
    q.add_argument("--figures", help="folder for the Figs 10-11 like plots")
    q.add_argument("--params", help="parameter file (default: the shipped railmr.yaml)")
    q.add_argument("--epochs", type=int, help="override anfis.epochs")
    q.add_argument("--seed", type=int, help="override anfis.seed")
    q.add_argument("--excitation", choices=("paper", "loop", "envelope"), default="paper",
                   help="paper: the 0-3 Hz random data of section 3.2.1 (the default model); loop: piston "
                        "velocity and current of observer-skyhook runs on anfis.loop_seeds (errata A6, "
                        "hinf-unscheduled's model); envelope: the same of hinf-ideal-inverse runs on anfis.loop_seeds "
                        "at every controller.schedule_speeds_kmh (errata A7, the scheduled hinf's model)")
    q.set_defaults(func=cmd_train_anfis)

    q = sub.add_parser("estimator", help="velocity-estimator error on a passive run")
    q.add_argument("--json", help="write the error report to this JSON file")
    q.add_argument("--figures", help="folder for the plot")
    q.add_argument("--params", help="parameter file (default: the shipped railmr.yaml)")
    q.add_argument("--seed", type=int, default=1)
    q.set_defaults(func=cmd_estimator)


def _write_json(path, obj) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")


def _tqdm(**kw):
    return tqdm(file=sys.stderr, dynamic_ncols=True, **kw)


def cmd_loops(args) -> int:
    res = loops(load_params(args.params).damper, args.out)
    print(res["markdown"], end="")
    print(f"figure: {res['figure']}")
    _write_json(args.json, {"peak_force_n": res["peak_force_n"]})
    return 0


def cmd_rig_data(args) -> int:
    recs = synthetic_rig_tests(load_params(args.params).damper, rate_hz=args.rate_hz,
                               force_noise=args.force_noise, displacement_noise_m=args.displacement_noise_m,
                               seed=args.seed)
    paths = write_rig_folder(recs, args.out)
    print(f"wrote {len(paths)} rig tests to {args.out}")
    return 0


def cmd_identify(args) -> int:
    records = load_rig_data(args.data)
    base = load_params(args.params).damper
    bar = _tqdm(total=args.maxiter, desc="identify (DE generations)", unit="gen")

    def progress(gen, best):
        bar.update(1)
        bar.set_postfix(mean_Et=f"{best:.4f}")

    try:
        res = identify(records, base, seed=args.seed, maxiter=args.maxiter, popsize=args.popsize,
                       points_per_cycle=args.points_per_cycle, progress=progress)
    finally:
        bar.close()
    per = evaluate(res.params, records)
    comment = (f"from {len(records)} rig tests in {args.data}; mean E_t {sum(per.values()) / len(per):.4f}, "
               f"max {max(per.values()):.4f} (eq 24); differential evolution, {res.nit} generations, seed {args.seed}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(params_yaml(res.params, comment))
    for k, v in per.items():
        print(f"  E_t {k:>20s}: {v:.4f}")
    print(comment)
    print(f"wrote {args.out}")
    _write_json(args.json, {"e_t": per, "mean_e_t": sum(per.values()) / len(per), "generations": res.nit,
                            "params": {k: getattr(res.params, k) for k in res.params.__dataclass_fields__}})
    return 0


def cmd_train_anfis(args) -> int:
    params = load_params(args.params)
    damper, cfg = params.damper, params.anfis
    if args.epochs is not None:
        cfg = dataclasses.replace(cfg, epochs=args.epochs)
    if args.seed is not None:
        cfg = dataclasses.replace(cfg, seed=args.seed)
    if args.excitation == "loop":
        # the vehicle loop's own excitation (errata A6): observer-skyhook runs with the exact inverse
        vbar = _tqdm(total=len(cfg.loop_seeds), desc="vehicle runs for the training data", unit="run")
        try:
            data = loop_training_data(params, progress=lambda k, n: vbar.update(1))
        finally:
            vbar.close()
        trained_on = loop_trained_on(cfg.loop_seeds)
    elif args.excitation == "envelope":
        # the speed-scheduled hinf's own loop (exact inverse) at every grid speed (errata A7)
        speeds = params.controller.schedule_speeds_kmh
        vbar = _tqdm(total=len(cfg.loop_seeds) * len(speeds), desc="vehicle runs for the training data", unit="run")
        try:
            data = envelope_training_data(params, progress=lambda k, n: vbar.update(1))
        finally:
            vbar.close()
        trained_on = envelope_trained_on(cfg.loop_seeds, speeds, envelope_training_rates(params))
        damper = controller_damper_model(params)          # the model whose forces the data hold
    else:
        data = make_training_data(damper, cfg)
        trained_on = "section 3.2.1 synthetic data"
    bar = _tqdm(total=cfg.epochs, desc="train ANFIS (hybrid epochs)", unit="epoch")

    def progress(epoch, total, rmse):
        bar.update(1)
        if epoch % 10 == 0:
            bar.set_postfix(train_rmse_a=f"{rmse:.4f}")

    try:
        model, _hist = train_anfis(data, cfg, progress=progress, trained_on=trained_on)
    finally:
        bar.close()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    pred = model(data.inputs)
    tr = force_tracking(damper, data, pred)
    metrics = {k: v for k, v in tr.items() if isinstance(v, float)}
    metrics.update({"epochs": cfg.epochs, "seed": cfg.seed, "n_rules": model.n_rules,
                    "mfs_per_input": cfg.mfs_per_input})
    for k in ("train_force_nrmse", "check_force_nrmse", "train_current_rmse_a", "check_current_rmse_a"):
        print(f"  {k}: {metrics[k]:.4f}")
    print(f"wrote {args.out}")
    if args.figures:
        for p in anfis_figures(data, tr, args.figures):
            print(f"figure: {p}")
    _write_json(args.json, metrics)
    return 0


def cmd_estimator(args) -> int:
    params = load_params(args.params)
    rep = estimator_report(params.plant, params.velocity_estimator, seed=args.seed, figure_dir=args.figures)
    a = rep["recorded"]
    print(f"velocity estimate vs true piston velocity, passive run seed {rep['seed']} (t >= 0, after "
          f"{rep['warmup_s']:g} s warm-up): "
          f"RMS error {a['rms_error_m_s'][0]:.4f} / {a['rms_error_m_s'][1]:.4f} m/s "
          f"({100 * a['relative_rms_error'][0]:.1f} % / {100 * a['relative_rms_error'][1]:.1f} % of RMS)")
    _write_json(args.json, rep)
    return 0
