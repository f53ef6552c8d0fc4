"""Turn the JSON of validate_paper.py into the markdown tables of docs/validation.md.

    python benchmarks/validate_paper.py --sensitivity --sensitivity2 > docs/validation.json
    python benchmarks/validation_tables.py docs/validation.json
"""

from __future__ import annotations

import json
import sys


def kn(v):
    return "—" if v is None else f"{v / 1e3:.3f}"


def err(v, ref):
    return "" if v is None or ref is None else f" ({100 * (v - ref) / ref:+.1f} %)"


def main(path: str) -> int:
    r = json.load(open(path))
    print("| case | method | first bond (kN) | elastic limit (kN) | paper | through-crack (kN) | crack at PD-region edge (kN) | paper ultimate | steps | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for t in r["table"]:
        print(
            f"| {t['case']} | {t['method']} | {kn(t['first_failure_load'])} | {kn(t['elastic_limit_load'])}"
            f"{err(t['elastic_limit_load'], t['paper_elastic_limit'])} | {kn(t['paper_elastic_limit'])} | "
            f"{kn(t['ultimate_load'])}{err(t['ultimate_load'], t['paper_ultimate'])} | "
            f"{kn(t.get('crack_at_region_boundary_load'))}{err(t.get('crack_at_region_boundary_load'), t['paper_ultimate'])} | "
            f"{kn(t['paper_ultimate'])} | {t['steps']} | {t['wall_time_s']} |"
        )
    if r.get("paths"):
        print()
        print("| case | paper frame (kN) | records used (kN) | cracked particles nsm / pdfem | disagreement, exact particles | disagreement, within one horizon |")
        print("|---|---|---|---|---|---|")
        for p in r["paths"]:
            print(
                f"| {p['case']} | {kn(p['load'])} | {kn(p['record_loads'][0])} / {kn(p['record_loads'][1])} | "
                f"{p['cracked'][0]} / {p['cracked'][1]} | {100 * p['disagreement']:.0f} % | "
                f"{100 * p.get('disagreement_within_horizon', float('nan')):.0f} % |"
            )
    for group, base_case in (("sensitivity", "case I"), ("sensitivity_case2", "case II")):
        rows = r.get(group) or []
        if not rows:
            continue
        base = rows[0]
        print()
        print(f"Sensitivity, {base_case} (nsm), against the baseline row:")
        print()
        print("| variant | first bond (kN) | elastic limit (kN) | through-crack (kN) | crack at PD-region edge (kN) | broken bonds at stop |")
        print("|---|---|---|---|---|---|")
        for s in rows:
            print(
                f"| {s['variant']} | {kn(s['first_failure_load'])}{err(s['first_failure_load'], base['first_failure_load'])} | "
                f"{kn(s['elastic_limit_load'])}{err(s['elastic_limit_load'], base['elastic_limit_load'])} | "
                f"{kn(s['ultimate_load'])} | {kn(s.get('crack_at_region_boundary_load'))} | {s['broken_bonds']} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
