# Scenarios side by side (issue 17): `snakemake -j2 compare` (common.smk: COMPARED, robustness_paths).


# A trained agent in another scenario (robustness): the top sets' cells are the studies' validation cells.
rule robustness_paths:
    input:
        meta=lambda wc: f"{trained_cell(wc)}/{L.CELL_META}",
        agent=lambda wc: f"{trained_cell(wc)}/{L.CELL_AGENT}",
    output:
        ROBUSTNESS_FILE,
    wildcard_constraints:
        trained="[a-z][a-z0-9_]*",
        scenario="[a-z][a-z0-9_]*",
    log:
        out=f"{L.compare_root(PRESET)}/logs/robustness/{{trained}}/{{obs}}_rep{{rep}}_in-{{scenario}}.log",
        benchmark=f"{L.compare_root(PRESET)}/benchmarks/robustness/{{trained}}/{{obs}}_rep{{rep}}_in-{{scenario}}.tsv",
    params:
        config=whole_config,
        cell=trained_cell,
        seconds=TEST_SECONDS,
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe evaluate --cell {params.cell} --config-json {params.config:q} --scenario {wildcards.scenario}"
        " --seconds {params.seconds} --out {output} --benchmark {log.benchmark} > {log.out} 2>&1"


rule compare:
    input:
        models=[f"{d}/{L.MODEL}" for d in COMPARED.values()],
        cells=[f"{d}/{L.CELLS_TABLE}" for d in COMPARED.values()],
        terms=[f"{d}/{L.analysis_table('terms_reduced')}" for d in COMPARED.values()],
        cfgs=[f"{d}/{L.CONFIG}" for d in COMPARED.values()],  # each directory's scenario name
        robustness=robustness_paths,
    output:
        page=f"{L.compare_root(PRESET)}/compare.html",
    log:
        f"{L.compare_root(PRESET)}/compare.log",
    params:
        dirs=" ".join(COMPARED.values()),
        out=lambda wildcards, output: os.path.dirname(output.page),
        robustness=ROBUSTNESS,
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe compare --results {params.dirs} --out {params.out} --robustness {params.robustness}"
        " > {log} 2>&1"
