# The analysis's own error rates at this study's design and replication (issue 26): synthetic studies
# from known truths through the same `hexpipe analyze` code; the report states them beside the claims.
rule calibrate:
    input:
        cells=rules.collect_cells.output.cells,
        cfg=CFG,
    output:
        files=[P(f) for f in L.calibration_files()],
    log:
        out=P(f"{L.LOGS}/calibrate.log"),
        benchmark=P(f"{L.BENCHMARKS}/calibrate.tsv"),
    params:
        out=lambda wildcards, output: L.sibling(output.files[0], L.calibration_files()[0], L.CALIBRATION),
        calibration=[config.get("calibration", {}), config["presets"][PRESET].get("calibration", {})],
        analysis=config["analysis"],
        version=ANALYSIS_VERSION,  # a changed analysis re-analyses a finished study (hexpipe.doe)
    threads: 1
    # the longest job once the design cells are collected (253 s in the demo study, session 18; a validation cell 52 s):
    # started first, beside the validation cells, it no longer runs alone at the end (issue 27; measured in
    # session 13: 5.5 of the study's 5.6 idle core-minutes were this job alone in the tail)
    priority: 2
    conda:
        ENV
    shell:
        "hexpipe calibrate --config {input.cfg} --cells {input.cells} --out {params.out}"
        " --benchmark {log.benchmark} > {log.out} 2>&1"
