#!/usr/bin/env bash
# The identification of the lenses' residual field, rerun from nothing (issue 17, point 2;
# docs/fidelity.md, "The lenses' residual distortion, and how it was identified"): runs
# scenarios/identification.toml — the scan (each row the whole thesis suite on lens sets
# 1..n), the pooled fit of the RMS at 45 px and the medoid lens set of 24 — and writes the
# tables as Markdown, in docs/fidelity.md's layout, to OUT/identification.md.
#
#   scripts/identify.sh [OUT] [--size ci]   default OUT target/identification; about 9 min
#                                           at full size on 2 cores, seconds at CI size
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/identification}
shift || true
cargo run --release --quiet -- run scenarios/identification.toml --out "$out" "$@" >/dev/null
d=$out/trial0
md=$out/identification.md
{
  echo "| rms (px) | ℓ (px) | sets | FRE₃₆ | TRE₁₈ | K_T_R FRE | compensated | pivot |"
  echo "|---|---|---|---|---|---|---|---|"
  tail -n +2 "$d/identification_scan.csv" |
    awk -F, '{ printf "| %.2f | %g | %d | %.3f | %.3f | %.3f | %.3f | %.3f |\n", $1, $2, $3, $4, $5, $6, $7, $8 }'
  echo
  awk -F, 'NR > 1 { v[$1] = $3 } END {
    printf "Pooled fit: medians FRE₃₆ %.3f mm, K_T_R FRE %.3f mm; fitted rms %.3f px at ℓ = %g px.\n",
      v["id_fit_fre36_median_mm"], v["id_fit_robot_fre_median_mm"], v["id_fitted_rms_px"],
      v["id_fitted_correlation_px"]
    printf "Medoid lens set: %d.\n", v["id_medoid_lens_set"] }' "$out/trials_summary.csv"
  echo
  echo "| lens set | squared log distance to the medians |"
  echo "|---|---|"
  tail -n +2 "$d/identification_medoid.csv" | awk -F, '{ printf "| %d | %.4f |\n", $1, $2 }'
} >"$md"
cat "$md"
