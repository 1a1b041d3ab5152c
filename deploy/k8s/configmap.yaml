# The coordinator's config file and the site's campaign defaults.
apiVersion: v1
kind: ConfigMap
metadata:
  name: flapfarm-config
  labels:
    app.kubernetes.io/part-of: flapfarm
data:
  # Keys: coordinator/src/config.rs. The store URL comes from the flapfarm-db Secret
  # ($FLAPFARM_DB); the TLS files and the token file from Secrets mounted below
  # /etc/flapfarm (coordinator.yaml).
  coordinator.toml: |
    listen = "0.0.0.0:50051"
    metrics_listen = "0.0.0.0:9100"

    [lease]
    lease_timeout_ms = 10000
    max_attempts = 3

    [limits]
    max_message_mib = 16
    max_population = 10000
    max_generations = 100000
    max_jobs_per_campaign = 10000000
    max_watch_streams_per_client = 16

    [security]
    tls_cert = "/etc/flapfarm/tls/tls.crt"
    tls_key = "/etc/flapfarm/tls/tls.key"
    tokens_file = "/etc/flapfarm/tokens/tokens.toml"
---
# Campaign defaults users start from (docs/campaign.md): submit one with
#   kubectl -n flapfarm get configmap flapfarm-campaigns -o jsonpath='{.data.lift-power\.toml}'
# piped into SubmitCampaign (deploy/README.md).
apiVersion: v1
kind: ConfigMap
metadata:
  name: flapfarm-campaigns
  labels:
    app.kubernetes.io/part-of: flapfarm
data:
  lift-power.toml: |
    # The paper's experiment (maximise mean lift, minimise mean drive power) at
    # cluster size: a larger population than the paper's, same stroke and morphospace.
    name = "cluster-lift-power"
    seed = 2026

    [problem]
    type = "wing"
    engine = "chain"
    objectives = ["lift", "power"]
    hypervolume_reference = [0.0, 20.0]

    [problem.morphospace]
    span_min_m = 0.05
    span_max_m = 0.526
    b_max = 6

    [problem.sim]
    dt_s = 0.001
    warmup_cycles = 5
    cycles = 5

    [problem.sim.stroke]
    kind = "sinusoid"
    frequency_hz = 5.0
    amplitude_rad = 0.6981317007977318

    [nsga]
    population_size = 400
    generations = 200
  smoke.toml: |
    # A test problem through the same machinery: checks the farm in seconds.
    name = "cluster-smoke"
    seed = 1

    [problem]
    type = "test"
    name = "zdt1"

    [nsga]
    population_size = 100
    generations = 50
