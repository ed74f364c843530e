"""``quadtank identify``: fit the four surrogates and the oracle and print Table III (Section V-E)."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, replace

from quadtank.cli.options import finite, setup_of

__all__ = ["add_parser", "run"]


def add_parser(sub, shared: dict) -> argparse.ArgumentParser:
    """Add ``identify`` to the command line.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The command line's subcommands.
    shared : dict of argparse.ArgumentParser
        The shared options, as parents (:func:`quadtank.cli.options.shared_options`).

    Returns
    -------
    argparse.ArgumentParser
        The command's parser.
    """
    p = sub.add_parser("identify", parents=[shared["seed"], shared["record"], shared["fast"], shared["json"]],
                       help="fit and score the surrogates (Table III)")
    p.add_argument("--protocol", choices=("paper", "holdout"), default="paper",
                   help="paper: fit on the whole record, as the paper's code; holdout: fit on 0-2500 s, score after")
    p.add_argument("--no-cache", action="store_true", help="retrain the PINN even if a cached one exists")
    p.add_argument("--no-pinn", action="store_true",
                   help="fit and score every model but the PINN (whose full training takes about 5 minutes)")
    p.add_argument("--koopman", choices=("default", "table2"), default="default",
                   help="Koopman settings: default (h and sqrt|h|, no RBF) or table2 (the paper's 24 observables "
                        "and 8 RBFs)")
    p.add_argument("--pinn", choices=("default", "table2"), default="default",
                   help="PINN: default (scaled to the operating box, unclipped, physics residual on 10 000 "
                        "collocation points over it, 500 Adam epochs, at most 2000 L-BFGS iterations) or table2 "
                        "(the paper's: scaled to the data and clipped to it)")
    p.add_argument("--stability", choices=("enforce", "off"), default=None,
                   help="enforce (the default, but off with --fast): a bilinear model not proven stable over the "
                        "input box (no Lyapunov certificate) is fitted again under the certificate's constraint, or "
                        "replaced by the default settings, and the JSON says so; off: keep it, as the paper did")
    p.add_argument("--koopman-trials", type=int, default=0, metavar="N",
                   help="choose the Koopman settings (dictionary included) with an N-trial Optuna study inside "
                        "the training window first (default 0: --koopman)")
    p.add_argument("--storage", default=None, help="Optuna storage URL of that study (default: SQLite in the cache)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``quadtank identify`` with its parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The exit status.
    """
    from quadtank.sysid import identification, storage, tuning

    if not 0 <= args.koopman_trials <= storage.MAX_TRIALS:
        raise ValueError(f"--koopman-trials must be between 0 and {storage.MAX_TRIALS}, got {args.koopman_trials}")
    if args.storage is not None:
        if not args.koopman_trials:
            raise ValueError("--storage: it holds the Koopman study, so it needs --koopman-trials N")
        storage.check_storage(args.storage)
    data, setup = setup_of(args)
    h_est = identification.estimate(data, setup.filter, setup.params)
    if args.koopman_trials:
        # the study scores candidates on 2000-2500 s after fitting on 0-2000 s, whatever the protocol
        study = tuning.tune_koopman(data, h_est, args.koopman_trials, setup, settings=storage.StudySettings(storage=args.storage),
                                    progress=None, space="dictionary")
        setup = replace(setup, koopman=tuning.koopman_config(study))
    ident = identification.fit_models(data, setup, h_est=h_est, use_cache=not args.no_cache, progress=None,
                                      with_pinn=not args.no_pinn)
    res = identification.evaluate(ident, data)
    keep = ("rmse", "mae", "nrmse", "vaf")
    pick = lambda table: {m: {t: {k: s[k] for k in keep} for t, s in tanks.items()} for m, tanks in table.items()}  # noqa: E731
    spectra = identification.spectra(ident.models["bilinear_koopman"])
    out = {
        "protocol": setup.protocol, "plant": args.plant, "seed": args.seed, "filter": setup.filter, "fast": bool(args.fast),
        "dt_s": ident.models["bilinear_koopman"].dt,
        "n_observables": ident.models["bilinear_koopman"].n_state,
        "koopman": asdict(ident.setup.koopman),
        "pinn": asdict(setup.pinn),
        "spectral_radius": spectra["spectral_radius"],
        "worst_spectral_radius": spectra["worst_spectral_radius"],
        "certificate": certificate(ident.models["bilinear_koopman"]),
        "stability": {"mode": setup.stability, "action": ident.stability["action"],
                      "regressor": ident.stability["regressor"],
                      "requested_worst_spectral_radius": ident.stability["requested"]},
        "models": pick(res["headline"]),
        "headline_depth": res["headline_depth"],
        "depths": {d: pick(table) for d, table in res["depths"].items()},
        "fit_seconds": ident.timings,
        "diverged": diverged(res["headline"], spectra),
    }
    if args.json:
        print(json.dumps(finite(out)))
    else:
        print(f"protocol {setup.protocol}, filter {setup.filter}, seed {args.seed}, Koopman {ident.setup.koopman.describe()}, "
              f"n_obs {out['n_observables']}, rho(A) {out['spectral_radius']:.5f}, worst rho {out['worst_spectral_radius']:.5f}"
              + ("" if ident.stability["action"] == "kept" else
                 f" (the settings asked for reached {ident.stability['requested']:.5f}: {ident.stability['action']})"))
        for name, tanks in out["models"].items():
            cells = "  ".join(f"{t} {s['rmse']:.4f} cm {s['vaf']:7.2f} %" for t, s in tanks.items())
            print(f"{name:17s} [{out['headline_depth'][name]}]  {cells}")
    return 0


def diverged(headline: dict, spectra: dict) -> dict:
    """Models whose headline prediction diverged, each with the reason."""
    out = {}
    for name, tanks in headline.items():
        bad = [t for t, sc in tanks.items() if sc.get("diverged")]
        if not bad:
            continue
        reason = f"the free run left the finite range on {', '.join(bad)}"
        if name == "bilinear_koopman" and spectra.get("worst_spectral_radius", 0.0) >= 1.0:
            reason += (f": the lifted operator is unstable (spectral radius up to {spectra['worst_spectral_radius']:.4f} "
                       "over the input box); --stability enforce, the default outside --fast, replaces it by a certified one")
        out[name] = reason
    return out


def certificate(model) -> dict:
    """What is proven about the bilinear model over the input box, beside what the grid checks."""
    from quadtank import koopman

    cert = koopman.certify(model)
    return {"certified": cert.certified, "rho": cert.rho if cert.certified else None,
            "corner_spectral_radius": cert.corner_radius, "input_box_v": [cert.low, cert.high],
            "statement": cert.describe()}
