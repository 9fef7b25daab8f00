# The eigenhrl service on one host: router -> learner -> 2 actors, router -> spectral worker
# (+ optional Rerun viewer).
#
#   EIGENHRL_RUN_ID=myrun process-compose -f deploy/process-compose.yaml up
#   python -m deploy up -f deploy/process-compose.yaml      # the bundled runner, no process-compose needed
#
# Readiness probes ask for up to 30 s (--wait) and run every 10 s: a probe is a Python start,
# and probing every 2 s slowed the learner on 2 cores (docs/results.md, "The distributed service").
#
# Processes take their settings from environment variables (every flag has one; see --help):
# EIGENHRL_<FLAG> for what every process shares (the world and the run: EIGENHRL_SIZE,
# EIGENHRL_ZENOH_CONNECT, ...), EIGENHRL_<PROCESS>_<FLAG> for a process' own
# (EIGENHRL_LEARNER_TOTAL_STEPS, EIGENHRL_ACTOR_NUM_ENVS, EIGENHRL_SPECTRAL_EVAL_EVERY, ...).
# The training settings are learner.config.TrainConfig's defaults, the ones bench/learning.py
# met its n=16 targets with; only the stop rule is set here.
#
# Cores: the spectral worker keeps one thread busy all the time, so the learner is told
# (EIGENHRL_LEARNER_HOST_BUSY=1) and takes the host's other cores (--threads 0, its default): one on a
# 2-core host. The actors act with one thread each, while the learner waits for their chunks; each
# steps 32 envs x 64 steps a chunk (its defaults), so the 2 together bring learner.local's 64 x 64 batch.
# The spectral worker runs at niceness 10 (--nice), its session's autogroup too when it leads one.
version: "0.5"
name: eigenhrl

environment:
  - PYTHONUNBUFFERED=1

processes:
  router:
    description: embedded Zenoh router (loopback by default)
    command: python -m plumbing.router
    log_location: runs/${EIGENHRL_RUN_ID}/logs/router.log
    readiness_probe:
      exec:
        command: python -m plumbing.probe router --timeout 1 --wait 30
      initial_delay_seconds: 1
      period_seconds: 10
      timeout_seconds: 40
      success_threshold: 1
      failure_threshold: 3
    availability:
      restart: on_failure
      backoff_seconds: 2
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 10

  learner:
    description: TRHPO updates on the actors' chunks; broadcasts versioned weights
    command: python -m learner
    environment:
      - EIGENHRL_LEARNER_EXIT_WHEN_DONE=1
      - EIGENHRL_LEARNER_TARGET_SUCCESS=0.95
      - EIGENHRL_LEARNER_TARGET_RATIO=1.2
      - EIGENHRL_LEARNER_HOST_BUSY=1
    log_location: runs/${EIGENHRL_RUN_ID}/logs/learner.log
    depends_on:
      router:
        condition: process_healthy
    readiness_probe:
      exec:
        command: python -m plumbing.probe learner --timeout 1 --wait 30
      initial_delay_seconds: 2
      period_seconds: 10
      timeout_seconds: 40
      success_threshold: 1
      failure_threshold: 3
    availability:
      restart: on_failure
      backoff_seconds: 3
      max_restarts: 5
      exit_on_end: true
    shutdown:
      signal: 15
      timeout_seconds: 20

  actor:
    description: rollout actors stepping batched four-room envs
    command: python -m actors
    replicas: 2
    log_location: runs/${EIGENHRL_RUN_ID}/logs/actor.log
    depends_on:
      learner:
        condition: process_healthy
    availability:
      restart: on_failure
      backoff_seconds: 2
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 10

  spectral:
    description: learns Laplacian eigenfunctions from the actors' state-graph edges; broadcasts versioned weights
    command: python -m spectral_worker
    environment:
      # iterations between exact evaluations: the exact score of the room's 177 cells is cheap,
      # and the run's report reads the live score from these evaluations
      - EIGENHRL_SPECTRAL_EVAL_EVERY=25
      # once its score reaches 0.97 it trains a tenth of the time, leaving its core to the learner
      # and the actors, and trains all the time again if the score falls below (what it scored
      # in the main job: docs/results.md, "The spectral worker")
      - EIGENHRL_SPECTRAL_SETTLE_SCORE=0.97
      - EIGENHRL_SPECTRAL_SETTLED_DUTY=0.1
    log_location: runs/${EIGENHRL_RUN_ID}/logs/spectral.log
    depends_on:
      router:
        condition: process_healthy
    readiness_probe:
      exec:
        command: python -m plumbing.probe spectral --timeout 1 --wait 30
      initial_delay_seconds: 2
      period_seconds: 10
      timeout_seconds: 40
      success_threshold: 1
      failure_threshold: 3
    availability:
      restart: on_failure
      backoff_seconds: 3
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 15

  viewer:
    description: Rerun gRPC proxy and web viewer on loopback; every process streams to it while it still saves its .rrd
    # `python -m deploy up --view` starts it and sets EIGENHRL_RERUN=save+connect (which streams to port 9876);
    # with process-compose: EIGENHRL_RERUN=save+connect process-compose -f deploy/process-compose.yaml up
    #   router learner actor spectral viewer
    # then open http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy (or `rerun --connect`).
    # Disabled: the main job runs without it, and without a display.
    command: rerun --serve-web --bind 127.0.0.1 --port 9876 --web-viewer-port 9090
    disabled: true
    log_location: runs/${EIGENHRL_RUN_ID}/logs/viewer.log
    shutdown:
      signal: 15
      timeout_seconds: 5
