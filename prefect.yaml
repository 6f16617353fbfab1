# A Prefect deployment of the scheduled conversion, for operators who deploy with `prefect deploy`
# (the alternative to `howtransfer serve`, README "Scheduled conversion"). From this folder, with a
# running Prefect server (PREFECT_API_URL) and the corpus and output given by environment variables:
#
#   prefect work-pool create howtransfer --type process
#   HOWTRANSFER_CORPUS=/data/corpus HOWTRANSFER_OUT=/data/out prefect deploy --all
#   prefect worker start --pool howtransfer
#
# `{{ $VAR }}` is filled in from the environment when `prefect deploy` runs. No `pull` section:
# Prefect then runs each flow run in the folder `prefect deploy` was run from (this checkout).
# tests/flows/test_prefect_yaml.py checks the entrypoint and parameters against the flow.
name: howtransfer
prefect-version: 3.9.4

build: null
push: null

deployments:
  - name: howtransfer-corpus
    description: Convert the corpus as it is now (cached stages are skipped; new demos are converted).
    entrypoint: flows/convert.py:scheduled_convert
    parameters:
      corpus: "{{ $HOWTRANSFER_CORPUS }}"
      out: "{{ $HOWTRANSFER_OUT }}"
      config_json: {}        # e.g. {"hands_2d": {"backend": "precomputed"}}; missing keys: paper defaults
      until: null            # a stage name to stop after, e.g. contacts
      export: null           # e.g. {"dataset": /data/dataset, "repo_id": local/howtransfer}: keep a LeRobot dataset current
    schedules:
      - cron: "0 2 * * *"    # nightly at 02:00
        timezone: UTC
    work_pool:
      name: howtransfer
