# The report: one self-contained HTML page. Besides the figures and tables it reads every design and
# validation cell's cell.json (provenance, wall times) and the jobs' Snakemake benchmarks.
rule report:
    input:
        cfg=CFG,
        manifest=P(L.MANIFEST),
        design=P(L.DESIGN),
        aliases=P(L.ALIASES),
        cells=P(L.CELLS_TABLE),
        model=P(L.MODEL),
        analysis=ANALYSIS_TABLES,
        budgets=BUDGET_TABLES,
        calibration=[P(f) for f in L.calibration_files()],
        validation=P(L.VALIDATION),
        validation_cells=P(L.VALIDATION_CELLS),
        follow=P(L.FOLLOW_META),
        meta=cell_files(DESIGN_SETS, L.CELL_META),
        validation_meta=validation_files(L.CELL_META),
    output:
        report(
            P(L.REPORT),
            caption="../report/report.rst",
            category="Report",
            labels={"file": "report.html", "content": "the study's own report", "format": "HTML"},
        ),
    log:
        P(f"{L.LOGS}/report.log"),
    benchmark:
        P(f"{L.BENCHMARKS}/report.tsv"),
    params:
        results=lambda wildcards, input: L.root_of(input.cfg, L.CONFIG),
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe report --results {params.results} --config {input.cfg} --out {output} > {log} 2>&1"
