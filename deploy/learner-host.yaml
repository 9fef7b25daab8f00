# The learner host of a run across hosts: the run's hub router, the learner and the spectral worker.
# The actors run on other hosts (deploy/actor-host.yaml), whose routers join this one.
#
#   EIGENHRL_RUN_ID=myrun EIGENHRL_HUB_ENDPOINT=tls/10.0.0.1:7448 \
#     python -m deploy up -f deploy/learner-host.yaml --follow learner
#
# EIGENHRL_HUB_ENDPOINT is where the actor hosts reach this host's router: tls/<address>:<port>, the address
# they connect to (an IP or a DNS name; the router's certificate is made for it). The router listens there and
# on loopback (EIGENHRL_ZENOH_LISTEN, default tcp/127.0.0.1:7447), where this host's processes connect.
#
# Secured as deploy/process-compose.secured.yaml, and more: the `secrets` process keeps the run's credentials
# (runs/<run-id>/secrets/, made on the first start; python -m plumbing.credentials init --keep) and adds a CA
# and the router's TLS certificate. Copy that folder to every actor host before starting it there
# (scp -rp runs/<run-id>/secrets actorhost:eigenhrl/runs/<run-id>/). Every session authenticates, the routers
# enforce the run's access rules on their own host's sessions and relay between each other
# (protocol/access.py), and the link between hosts is TLS. A plaintext link needs --allow-plaintext-remote,
# which this file does not give.
#
# The training settings are the shipped file's (deploy/process-compose.yaml); tests/test_deploy.py checks
# that this file runs its processes as the secured profile does, with the hub's endpoint and TLS added.
version: "0.5"
name: eigenhrl-learner-host

environment:
  - PYTHONUNBUFFERED=1

processes:
  secrets:
    description: the run's credentials (kept if there), a CA and the hub router's TLS certificate
    command: python -m plumbing.credentials init --keep --tls-for "${EIGENHRL_HUB_ENDPOINT}"
    log_location: runs/${EIGENHRL_RUN_ID}/logs/secrets.log
    availability:
      restart: "no"

  router:
    description: the run's hub, on loopback for this host and on EIGENHRL_HUB_ENDPOINT (TLS) for the actor hosts
    command: python -m plumbing.router --hub "${EIGENHRL_HUB_ENDPOINT}"
    environment:
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/router.json
      - EIGENHRL_ZENOH_TLS_CERT=runs/${EIGENHRL_RUN_ID}/secrets/router.pem
      - EIGENHRL_ZENOH_TLS_KEY=runs/${EIGENHRL_RUN_ID}/secrets/router.key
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

  spectral:
    description: learns Laplacian eigenfunctions from the actors' state-graph edges; broadcasts versioned weights
    command: python -m spectral_worker
    environment:
      # as in the shipped file (deploy/process-compose.yaml says why)
      - EIGENHRL_SPECTRAL_EVAL_EVERY=25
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
