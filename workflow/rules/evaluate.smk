# Test paths (SPEC §7 item 8): the cell's final actor from 7 start offsets for 30 s.
rule evaluate_cell:
    input:
        meta=f"{CELLS}/{{obs}}/rep{{rep}}/cell.json",
        agent=f"{CELLS}/{{obs}}/rep{{rep}}/agent.pt",
    output:
        f"{CELLS}/{{obs}}/rep{{rep}}/paths.parquet",
    log:
        f"{R}/logs/evaluate/{{obs}}_rep{{rep}}.log",
    benchmark:
        f"{R}/benchmarks/evaluate/{{obs}}_rep{{rep}}.tsv",
    params:
        cfg=CFG,
        cell=lambda wc: f"{CELLS}/{wc.obs}/rep{wc.rep}",
        test_paths=config["test_paths"],
        # a preset may shorten the test paths (smoke: plumbing only); otherwise test_paths.seconds
        seconds=BUDGET.get("test_seconds", config["test_paths"]["seconds"]),
    threads: 1
    shell:
        "hexpipe evaluate --cell {params.cell} --config {params.cfg} --seconds {params.seconds}"
        " --out {output} > {log} 2>&1"


rule collect_cells:
    input:
        design=f"{R}/design/design.parquet",
        meta=cell_files(DESIGN_SETS, "cell.json"),
        paths=cell_files(DESIGN_SETS, "paths.parquet"),
    output:
        cells=report(f"{R}/tables/cells.parquet", category="Cells"),
        curves=f"{R}/tables/curves.parquet",
        paths=f"{R}/tables/paths.parquet",
    log:
        f"{R}/logs/collect_cells.log",
    benchmark:
        f"{R}/benchmarks/collect_cells.tsv",
    params:
        replicants=REPLICANTS,
    threads: 1
    shell:
        "hexpipe cells --root {CELLS} --design {input.design} --replicants {params.replicants}"
        " --out {output.cells} --curves {output.curves} --paths {output.paths} > {log} 2>&1"
