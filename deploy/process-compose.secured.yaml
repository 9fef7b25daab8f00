# The secured profile: the shipped service (deploy/process-compose.yaml, the same processes and settings)
# with Zenoh's authentication and access control on.
#
#   python -m deploy up -f deploy/process-compose.secured.yaml --follow learner
#
# The `secrets` process writes fresh credentials for every role into runs/<run-id>/secrets/ (folder 0700,
# files 0600; python -m plumbing.credentials init) before anything else starts. Each process authenticates
# with its role's file (EIGENHRL_ZENOH_CREDENTIALS), readiness probes with the probe's, and the router,
# given its own, refuses every session without valid credentials and enforces the run's access rules
# (protocol/access.py): only actors put on traj and edges, only the learner on weights/policy, only the
# spectral worker on weights/spectral, and every role reaches only the keys it needs. Everything still
# binds to loopback; a non-loopback endpoint also needs TLS (--tls-*, or --allow-plaintext-remote).
# tests/test_deploy.py checks that this file differs from the shipped one by exactly that.
version: "0.5"
name: eigenhrl

environment:
  - PYTHONUNBUFFERED=1

processes:
  secrets:
    description: fresh credentials for every role, into runs/<run-id>/secrets/ (mode 0600)
    command: python -m plumbing.credentials init
    log_location: runs/${EIGENHRL_RUN_ID}/logs/secrets.log
    availability:
      restart: "no"

  router:
    description: embedded Zenoh router (loopback by default)
    command: python -m plumbing.router
    environment:
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/router.json
    depends_on:
      secrets:
        condition: process_completed_successfully
    log_location: runs/${EIGENHRL_RUN_ID}/logs/router.log
    readiness_probe:
      exec:
        command: python -m plumbing.probe router --timeout 1 --wait 30 --credentials runs/${EIGENHRL_RUN_ID}/secrets/probe.json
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
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/learner.json
    log_location: runs/${EIGENHRL_RUN_ID}/logs/learner.log
    depends_on:
      router:
        condition: process_healthy
    readiness_probe:
      exec:
        command: python -m plumbing.probe learner --timeout 1 --wait 30 --credentials runs/${EIGENHRL_RUN_ID}/secrets/probe.json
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
    environment:
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/actor.json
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
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/spectral.json
    log_location: runs/${EIGENHRL_RUN_ID}/logs/spectral.log
    depends_on:
      router:
        condition: process_healthy
    readiness_probe:
      exec:
        command: python -m plumbing.probe spectral --timeout 1 --wait 30 --credentials runs/${EIGENHRL_RUN_ID}/secrets/probe.json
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
