# @package _global_
# Where every app writes: `out=<dir>` is the run folder; under `-m` it is the sweep folder and each
# job gets a readable subfolder named by its overrides (e.g. `model.hidden=20,seed=0`).
hydra:
  run:
    dir: ${out}
  sweep:
    dir: ${out}
    subdir: ${hydra:job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys: [out, data.path, input, gt, corrector, checkpoint, device]
  callbacks:
    # Checks out= before Hydra creates it: an existing file or an unwritable place is one
    # `error: out: ...` line, not a traceback from Hydra's mkdir.
    run_folder_check:
      _target_: slam_ann.cli.common.RunFolderCheck
