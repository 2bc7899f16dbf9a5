#!/usr/bin/env bash
# The paper's whole pipeline, from nothing to the table: Algorithm 1 data of the training subject
# with each cover (gown, wet cloth), held-out data of the four evaluation participants and the two
# out-of-distribution people, the paper's training recipe, and Algorithm 2 trials of both tasks
# with the baselines. Every step resumes where it stopped when the script is run again.
#
#     bash experiments/reproduce.sh [OUT]      (default runs/reproduce; WORKERS=2, THREADS=2)
#
# Writes OUT/data/, OUT/models/estimator_{gown,wet_cloth}.pt with their training reports,
# OUT/evaluate-dressing/ and OUT/evaluate-bathing/ (results.json, results.md, figures), the
# ground-truth runs (dressing at seeds 0 and 1, bathing), OUT/fault_table.* and OUT/jerk_envelope.*
# (rerun in full each time: a few minutes), the dressing and bathing sweeps of
# experiments/sweeps/ (with Ray installed: pip install -e '.[sweep]') and OUT/timings.tsv (wall
# seconds per step).
set -euo pipefail

out=${1:-runs/reproduce}
workers=${WORKERS:-2}
threads=${THREADS:-2}
people=(participant1 participant2 participant3 participant4 ood_small ood_large)
mkdir -p "$out"
timings="$out/timings.tsv"

step() {  # step NAME COMMAND...: run it, record its wall time
    local name=$1 started=$SECONDS
    shift
    echo "== $name: $*"
    "$@"
    printf '%s\t%d\n' "$name" $((SECONDS - started)) >>"$timings"
}

for cover in gown wet_cloth; do
    step "collect $cover training" python -m capsim.collect --out "$out/data/${cover}_training" --cover "$cover" \
        --workers "$workers"
    for person in "${people[@]}"; do
        step "collect $cover $person" python -m capsim.collect --out "$out/data/$cover/$person" --cover "$cover" \
            --person "$person" --iterations 50 --seed 1 --workers "$workers"
    done
    step "train $cover" python -m capsim.train --data "$out/data/${cover}_training" \
        --out "$out/models/estimator_$cover.pt" --threads "$threads" \
        --eval-data "${people[@]/#/$out/data/$cover/}"
done

step "evaluate dressing" python -m capsim.evaluate dressing --model "$out/models/estimator_gown.pt" --baselines \
    --workers "$workers" --out "$out/evaluate-dressing"
step "evaluate bathing" python -m capsim.evaluate bathing --model "$out/models/estimator_wet_cloth.pt" --baselines \
    --workers "$workers" --out "$out/evaluate-bathing"
for seed in 0 1; do
    step "evaluate dressing ground truth seed $seed" python -m capsim.evaluate dressing --estimator ground-truth \
        --seed "$seed" --workers "$workers" --out "$out/evaluate-ground-truth-dressing-seed$seed"
done
step "evaluate bathing ground truth" python -m capsim.evaluate bathing --estimator ground-truth --workers "$workers" \
    --out "$out/evaluate-ground-truth-bathing"
for table in fault_table jerk_envelope; do
    step "$table" python "experiments/$table.py" --out "$out" --workers "$workers" \
        --gown-model "$out/models/estimator_gown.pt" --wet-cloth-model "$out/models/estimator_wet_cloth.pt"
done
if python -c "import ray" 2>/dev/null; then  # the sweeps need the optional extra .[sweep]
    mkdir -p "$out/sweeps"
    for spec in experiments/sweeps/dressing_*.toml experiments/sweeps/bathing_*.toml; do
        name=$(basename "$spec" .toml)
        cover=gown
        [[ $name == bathing_* ]] && cover=wet_cloth
        # The same spec with this run's model (the ground-truth cells do not load it).
        sed "/^\[fixed\]/a model = \"$(realpath "$out/models/estimator_$cover.pt")\"" "$spec" >"$out/sweeps/$name.toml"
        step "sweep $name" python -m capsim.sweep "$out/sweeps/$name.toml" --out "$out/sweeps/$name"
    done
    step "sweep report dressing" python experiments/dressing_sweeps.py --sweeps "$out/sweeps" --out "$out"
    step "sweep report bathing" python experiments/bathing_sweeps.py --sweeps "$out/sweeps" --out "$out"
fi
echo "done: $out (wall times in $timings)"
