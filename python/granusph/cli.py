"""The ``granusph`` command line: ``granusph validate`` and ``granusph bench``."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def _validate(args) -> int:
    from . import validation

    cases = validation.full_cases() if args.full else validation.quick_cases()
    print(f"granusph validate: {'full' if args.full else 'quick'} suite, {len(cases)} runs, "
          f"output in {args.output}")
    results = validation.run_suite(cases, args.output, threads=args.threads,
                                   ensemble=args.ensemble, processes=args.processes)
    failed = [r for r in results if "failed" in r]
    if failed:
        print(f"granusph validate: {len(failed)} of {len(results)} runs failed (stopped "
              f"unstable; listed in {args.output}/results.md)", file=sys.stderr)
        return 1
    return 0


def _bench(args) -> int:
    from . import benchmark

    benchmark.main((["--output", args.output] if args.output is not None else [])
                   + ["--scaling-rounds", str(args.scaling_rounds),
                    "--flatness-rounds", str(args.flatness_rounds),
                    "--seconds", str(args.seconds)]
                   + (["--sizes", *map(str, args.sizes)] if args.sizes else [])
                   + (["--quick"] if args.quick else [])
                   + (["--no-accuracy"] if args.no_accuracy else [])
                   + (["--store-kernel-gradients"] if args.store_kernel_gradients else [])
                   + (["--threads", *map(str, args.threads)] if args.threads else [])
                   + (["--seed-case", args.seed_case] if args.seed_case else [])
                   + (["--seed-steps", str(args.seed_steps)]
                      if args.seed_steps is not None else []),
                   prog="granusph bench")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="granusph", description="granusph command line")
    sub = parser.add_subparsers(dest="command", required=True)
    v = sub.add_parser("validate", help="run the validation cases against the experiments")
    mode = v.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="coarse subset, minutes (default)")
    mode.add_argument("--full", action="store_true",
                      help="every case at the paper's resolution and the resolution studies")
    v.add_argument("--output", default="granusph-validation",
                   help="output folder (default ./granusph-validation); the exit code is 1 "
                   "where a run stopped unstable also with the rerun's options")
    v.add_argument("--threads", type=int, default=None)
    v.add_argument("--ensemble", type=int, default=1, metavar="N",
                   help="run each column case N times from starts perturbed by up to 1%% of "
                   "the spacing and report means with their one-run standard deviations "
                   "(default 1)")
    v.add_argument("--processes", type=int, default=1, metavar="P",
                   help="run an ensemble's members in P worker processes side by side "
                   "(results unchanged; with --threads 1, P = the number of cores uses "
                   "them best on small scenes; default 1)")
    v.set_defaults(func=_validate)
    b = sub.add_parser("bench", help="throughput table (particle-steps/s against size), "
                       "scaling table (two threads against one) and speed-against-error "
                       "table (the 2D a = 2 column at several spacings); or, with "
                       "--seed-case, the seed's largest case timed against its target")
    b.add_argument("--quick", action="store_true", help="small sizes and coarse spacings only")
    b.add_argument("--no-accuracy", action="store_true",
                   help="skip the speed-against-error table")
    b.add_argument("--scaling-rounds", type=int, default=5, metavar="R",
                   help="rounds of the scaling table (two threads against one on the large "
                   "cases, each round bracketed by compute and memory probes of the "
                   "machine; default 5, 0 skips it)")
    b.add_argument("--flatness-rounds", type=int, default=0, metavar="R",
                   help="rounds of the flatness table: the cost per particle-step against "
                   "size over the same early steps of fresh scenes, each timing bracketed "
                   "by compute probes (default 0, which skips it)")
    b.add_argument("--store-kernel-gradients", action="store_true",
                   help="time the 3D cases with Simulation(store_kernel_gradients=True), "
                   "which costs about 1.1 KiB a particle more")
    b.add_argument("--output", default=None,
                   help="JSON output file (default granusph-bench.json; "
                   "granusph-seed-case.json with --seed-case)")
    b.add_argument("--seconds", type=float, default=1.0,
                   help="wall time of each timed repeat (s; default 1)")
    b.add_argument("--sizes", type=int, nargs="+", metavar="N",
                   help="only these of the table's particle counts (1000, 10000, ...)")
    b.set_defaults(func=_bench)
    b.add_argument("--threads", type=int, nargs="+", default=None, metavar="T",
                   help="thread counts of the throughput table (default 1 2; --seed-case "
                   "runs on the largest)")
    from .benchmark import add_seed_case_arguments

    add_seed_case_arguments(b)
    args = parser.parse_args(argv)
    threads = args.threads if isinstance(args.threads, list) else [args.threads]
    for t in (t for t in threads if t is not None):
        if not 1 <= t <= 1024:
            parser.error(f"argument --threads: {t} is not a thread count, must be in [1, 1024]")
    if args.command == "validate" and args.ensemble < 1:
        parser.error(f"argument --ensemble: {args.ensemble} is not an ensemble size, must be >= 1")
    if args.command == "bench" and args.scaling_rounds < 0:
        parser.error(f"argument --scaling-rounds: {args.scaling_rounds} is not a round count, "
                     "must be >= 0")
    if args.command == "bench" and args.flatness_rounds < 0:
        parser.error(f"argument --flatness-rounds: {args.flatness_rounds} is not a round "
                     "count, must be >= 0")
    if args.command == "validate" and args.processes < 1:
        parser.error(f"argument --processes: {args.processes} is not a process count, must be >= 1")
    if args.command == "validate":
        from .errors import ParameterError
        from .validation import _output_folder

        try:
            _output_folder(args.output)
        except ParameterError as e:
            parser.error(str(e))
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
