# One training cell per (observation set, replicant); resumable from its own checkpoint (<cell>.ckpt).
rule train_cell:
    output:
        **L.train_outputs(CELL),
    log:
        out=P(f"{L.LOGS}/train/{{obs}}_rep{{rep}}.log"),
        benchmark=P(f"{L.BENCHMARKS}/train/{{obs}}_rep{{rep}}.tsv"),
    params:
        # unused by the command; kept so that the params a study recorded before issue 29 still match
        # (docs/decisions.md, "Rerun triggers"): an upgrade retrains nothing
        cfg=CFG,
        config=whole_config,
        preset=PRESET,
        out=lambda wc: CELL.format(obs=wc.obs, rep=wc.rep),
        train=train_params,
    threads: 1
    conda:
        ENV
    priority: 1  # all cells train before their test paths: the longest jobs first, the short ones fill the end (issue 27)
    resources:
        runtime=lambda wc: {"smoke": 10, "demo": 30}.get(PRESET, 720),
        mem_mb=lambda wc: 2000 if PRESET != "thesis" else 12000,
    shell:
        "hexpipe train --observations {wildcards.obs} --replicant {wildcards.rep} --preset {params.preset}"
        " --config-json {params.config:q} --threads {threads} --out {params.out}"
        " --benchmark {log.benchmark} > {log.out} 2>&1"
