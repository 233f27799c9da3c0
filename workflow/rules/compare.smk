# Scenarios side by side (issue 17): `snakemake -j2 compare` compares every scenario of this preset whose
# study has finished (its model.json exists); run a scenario's study first with --config scenario=NAME.
COMPARED = [
    L.root(PRESET, s)
    for s in ["flat", *sorted(config.get("scenarios") or {})]
    if os.path.exists(f"{L.root(PRESET, s)}/{L.MODEL}")
]


rule compare:
    input:
        models=[f"{d}/{L.MODEL}" for d in COMPARED],
        cells=[f"{d}/{L.CELLS_TABLE}" for d in COMPARED],
        terms=[f"{d}/{L.analysis_table('terms_reduced')}" for d in COMPARED],
        cfgs=[f"{d}/{L.CONFIG}" for d in COMPARED],  # each directory's scenario name
    output:
        f"{L.compare_root(PRESET)}/compare.html",
    log:
        f"{L.compare_root(PRESET)}/compare.log",
    params:
        dirs=" ".join(COMPARED),
        out=L.compare_root(PRESET),
    threads: 1
    shell:
        "hexpipe compare --results {params.dirs} --out {params.out} > {log} 2>&1"
