# The effective configuration, results/<preset>/config.yaml (issue 29): written by this job, never
# while the DAG is parsed, so `snakemake -n`, `--lint` and `--report` write nothing. Its params are the
# config itself: Snakemake's params trigger rewrites it exactly when the config changes, and the stages
# that take it as input (analysis, validation, figures, report) rerun then; an unchanged rerun touches
# nothing. The cell stages do not read it (common.smk, whole_config).
rule effective_config:
    output:
        report(
            CFG,
            caption="../report/config.rst",
            category="Study",
            labels={"file": "config.yaml", "content": "effective configuration", "format": "YAML"},
        ),
    log:
        P(f"{L.LOGS}/effective_config.log"),
    params:
        config=CONFIG_JSON,
    localrule: True
    threads: 1
    conda:
        ENV
    shell:
        "hexpipe config --config-json {params.config:q} --write {output} > {log} 2>&1"
