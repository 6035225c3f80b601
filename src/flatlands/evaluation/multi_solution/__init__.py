"""The synthetic multi-solution study (paper supplementary, "Synthetic Multi-Solution Inverse
Problem"; SPEC §5 "Multi-solution study").

Several observations of one space (J >= 2, five in the paper) are merged into one
conditioning input that every one of their ground-truth floor maps solves:

- F_obs^syn = AND_i F_obs^(i) (floor seen as floor by every input);
- V^syn = AND_i V^(i);
- Delta_d: cells *observed in every input* whose observed label disagrees (observed floor
  in some inputs, observed non-floor in others); they are promoted to unobserved;
- U^syn = ((OR_i U^(i)) | Delta_d) & V^syn, so U <= V holds;
- G^(j) = F*^(j) & V^syn, the J solutions; M_eval = U^syn & V^syn.

"Observed in input i" means O^(i) = V^(i) & ~U^(i) (the observation's own footprint), and
its observed label is F_obs^(i). A cell valid in one input and invalid in another is not
observed in the second, so it never enters Delta_d; it is outside V^syn anyway and so
outside M_eval and the observed region V^syn & ~U^syn: whichever way it were counted, no
metric and no conditioning map would change. By construction every G^(j) equals F_obs^syn
on the observed valid cells V^syn & ~U^syn; :func:`build_case` checks it, and the SPEC §2
invariants, for every solution.

A method completes (F_obs^syn, U^syn) with K samples (K = 1 for a deterministic method,
as the paper's table does) and is scored with :func:`flatlands.metrics.multi_solution`
(d_p->g, d_g->p, d_sym, coverage, diversity; Jaccard distances on M_eval).

:func:`flatlands.workflows.multi_solution.run_study` writes ``OUT/``:

- ``cases/<name>.npz``: the case's maps and obs ids (a rerun refuses a different case
  under the same name);
- ``samples/<label>/<name>.npz``: each method's bool ``(K, H, W)`` samples and seed; a
  rerun loads them instead of sampling again (resumable);
- ``multi_solution.csv`` (one row per case x method), ``multi_solution.json`` (cases,
  per-method mean and std over cases, the rows) and ``multi_solution.md`` (the table).
"""

from flatlands.evaluation.multi_solution.case import (
    DEFAULT_SIZE,
    MultiSolutionCase,
    as_observation,
    build_case,
    case_summary,
    check_case,
)
from flatlands.evaluation.multi_solution.outputs import (
    CSV_COLUMNS,
    CSV_FILE,
    JSON_FILE,
    MARKDOWN_FILE,
    METRIC_HEADERS,
    METRICS,
    load_study,
    method_summary,
    render_study,
    write_study,
)
from flatlands.evaluation.multi_solution.selection import (
    ACROSS_MAX_UNOBSERVED,
    DEFAULT_POOL,
    SCOPES,
    floor_iou_matrix,
    greedy_group,
    observed_floor_scores,
    scene_key,
    select_groups,
    unobserved_fraction,
)
from flatlands.evaluation.multi_solution.storage import (
    CASES_DIR,
    SAMPLES_DIR,
    case_path,
    case_samples,
    load_case,
    load_samples,
    safe_label,
    samples_path,
    save_case,
    store_case,
)

__all__ = [
    "ACROSS_MAX_UNOBSERVED", "CASES_DIR", "CSV_COLUMNS", "CSV_FILE", "DEFAULT_POOL",
    "DEFAULT_SIZE", "JSON_FILE", "MARKDOWN_FILE", "METRICS", "METRIC_HEADERS", "SAMPLES_DIR",
    "SCOPES", "MultiSolutionCase", "as_observation", "build_case", "case_path", "case_samples",
    "case_summary", "check_case", "floor_iou_matrix", "greedy_group", "load_case",
    "load_samples", "load_study", "method_summary", "observed_floor_scores", "render_study",
    "safe_label", "samples_path", "save_case", "scene_key", "select_groups", "store_case",
    "unobserved_fraction", "write_study",
]
