"""Leave-one-out localization on a folder of real panoramas (gsvloc.protocol).

    python bench/bench_streetview.py [FOLDER] [--every K] [--offsets 0,90,180,270] [--options opts.json]
    python bench/bench_streetview.py --singapore          # also cross-decade, heading unknown

Singapore's panoramas have no heading: those of the database year get theirs from
each other (gsvloc.headings), the query's view heading is searched.

For each query panorama that has enough neighbours, a degraded 640x480 phone view
is localized against the other panoramas near it with `localize_frame` and the
default options. Prints the ok rate, the median and 90th percentile error, the
confident wrong answers (ok but more than 3 m off), the fraction of ok results whose
truth lies inside the reported 99 % ellipse, per-status counts, per-panorama match
counts per stage, the n used and the median timings per stage.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


import gsvloc
from gsvloc import protocol
from gsvloc.headings import estimate_pano_headings

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "streetview"


def print_summary(title: str, s: dict) -> None:
    print(f"\n## {title}")
    print(f"queries {s['queries']}, ok {s['ok']} ({100 * s['ok_rate']:.0f} %), median {s['median_m']:.2f} m, "
          f"p90 {s['p90_m']:.2f} m, max {s['max_m']:.2f} m")
    print(f"ok but > 3 m off: {s['wrong_over_3m']} ({100 * s['wrong_rate']:.1f} % of ok); truth inside the "
          f"99 % ellipse: {100 * s['inside_99_rate']:.0f} %; median heading error {s['median_heading_error_deg']:.2f} deg")
    print("statuses: " + ", ".join(f"{k} {v}" for k, v in sorted(s["statuses"].items())))
    print("n used (ok): " + ", ".join(f"n={k}: {v}" for k, v in sorted(s["n_used"].items())))
    print("median per panorama: " + ", ".join(f"{k} {v:.0f}" for k, v in s["median_per_panorama"].items()))
    print("median ms: " + ", ".join(f"{k} {v:.0f}" for k, v in s["median_timings_ms"].items()))


def run(queries, options, verbose: bool) -> list:
    outcomes = []
    for q in queries:
        o = protocol.run_query(q, options=options)
        outcomes.append(o)
        if verbose:
            r = o.result
            print(f"  {q.pano_id} {q.offset_deg:5.0f}  {o.status:22s} err {o.error_m:6.2f} m  n {r.min_common_panoramas}"
                  f"  tracks {r.num_tracks:4d} inl {r.num_inliers:4d}  "
                  + " ".join(f"{u.num_matches}/{u.num_kvld}/{u.num_verified}/{u.num_tracks}" for u in r.panoramas)
                  + (f"  {r.message}" if not o.result.ok else ""), flush=True)
    return outcomes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default=str(SHARED / "frankfurt"))
    parser.add_argument("--every", type=int, default=1, help="query every k-th qualifying panorama")
    parser.add_argument("--offsets", default="0,90,180,270", help="heading offsets, deg")
    parser.add_argument("--options", help="a JSON file of LocalizeOptions fields")
    parser.add_argument("--singapore", action="store_true", help="also run the cross-decade Singapore queries")
    parser.add_argument("--no-frankfurt", action="store_true")
    parser.add_argument("--json", help="write the summaries to this file")
    parser.add_argument("-v", "--verbose", action="store_true", help="one line per query")
    args = parser.parse_args(argv)
    options = json.loads(Path(args.options).read_text()) if args.options else None
    offsets = [float(x) for x in args.offsets.split(",")]
    summaries = {}
    if not args.no_frankfurt:
        panoramas = protocol.load_folder(args.folder)
        indices = protocol.qualifying(panoramas, protocol.ProtocolOptions())[::args.every]
        queries = protocol.make_queries(panoramas, indices, offsets)
        outcomes = run(queries, options, args.verbose)
        summaries[args.folder] = protocol.summarize(outcomes)
        print_summary(f"{args.folder}: {len(indices)} query panoramas x offsets {args.offsets}",
                      summaries[args.folder])
    if args.singapore:
        panoramas = protocol.load_folder(SHARED / "singapore_2013_2023")
        gsvloc.clear_view_cache()
        outcomes = []
        po = protocol.ProtocolOptions(heading_known=False, neighbour_radius_m=60.0, min_neighbours=1)
        for year in ("2013", "2023"):
            queries_from = [i for i, p in enumerate(panoramas) if Path(p.image_path).name.startswith(year)]
            others = [p for p in panoramas if not Path(p.image_path).name.startswith(year)]
            estimates = estimate_pano_headings(others)
            for e in estimates.values():
                print(f"  heading of {e.pano_id} (other year): " + (
                    f"{e.heading_deg:.1f} deg from {', '.join(e.neighbours)}, {e.num_inliers} inliers" if e.ok
                    else f"none: {e.message}"))
            database = [dataclasses.replace(p, heading_deg=estimates[p.pano_id].heading_deg) for p in others
                        if estimates[p.pano_id].ok]
            queries = protocol.make_queries(panoramas, queries_from, offsets, po, database=database)
            outcomes += run(queries, options, args.verbose)
        summaries["singapore"] = protocol.summarize(outcomes)
        print_summary("Singapore 2013 <-> 2023, heading unknown", summaries["singapore"])
    if args.json:
        Path(args.json).write_text(json.dumps(summaries, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
