"""``evgrid thresholds``: print epsilon, eta and delta for a prediction discount rate."""

from __future__ import annotations

import argparse
import json

from evgrid.errors import ParameterError
from evgrid.thresholds import PAPER_ALPHA_PRED, derive_thresholds, paper_thresholds


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "thresholds",
        help="print the thresholds epsilon, eta, delta of Algorithm 1",
        description=(
            "Print the threshold pairs of Algorithm 1: the paper's printed values (default, "
            "binary frame) or the values derived from the paper's conditions (--derived)."
        ),
    )
    parser.add_argument("--alpha-pred", type=float, default=PAPER_ALPHA_PRED,
                        help="prediction discount rate, in (0, 0.5) (default "
                        f"{PAPER_ALPHA_PRED:g}, the paper's)")
    parser.add_argument("--elements", type=int, default=2, metavar="N",
                        help="number of frame elements (default 2: free, occupied); "
                        "N > 2 needs --derived")
    parser.add_argument("--derived", action="store_true",
                        help="derive the thresholds from the paper's conditions instead of "
                        "printing its values")
    parser.add_argument("--prediction", choices=("categorical", "range"), default=None,
                        help="with --derived: the prediction masses delta ranges over "
                        "(default categorical)")
    parser.add_argument("--json", action="store_true", help="print JSON {epsilon, eta, delta}")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.prediction is not None and not args.derived:
        raise ParameterError(
            f"--prediction {args.prediction} applies to the derived thresholds only; add --derived"
        )
    if args.derived:
        thresholds = derive_thresholds(args.alpha_pred, args.elements,
                                       prediction=args.prediction or "categorical")
    else:
        if args.elements != 2:
            raise ParameterError(
                f"the paper prints thresholds for the binary frame only (--elements 2), got "
                f"--elements {args.elements}; add --derived for other frame sizes"
            )
        thresholds = paper_thresholds(args.alpha_pred)
    if args.json:
        print(json.dumps(thresholds.as_dict()))
        return 0
    source = "derived from the paper's conditions" if args.derived else "printed in the paper"
    print(f"thresholds for alpha_pred={args.alpha_pred:g}, {args.elements} elements ({source}):")
    for name, symbol in (("epsilon", "epsilon"), ("eta", "eta"), ("delta", "delta")):
        a, b = getattr(thresholds, name)
        print(f"  {symbol:8s} = ({a:.6g}, {b:.6g})")
    return 0
