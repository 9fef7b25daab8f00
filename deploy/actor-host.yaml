# An actor host of a run across hosts: a router that joins the learner host's (deploy/learner-host.yaml) and
# the actors, which connect to it on loopback.
#
#   EIGENHRL_RUN_ID=myrun EIGENHRL_HUB_ENDPOINT=tls/10.0.0.1:7448 EIGENHRL_HOST_ID=gpu2 \
#     python -m deploy up -f deploy/actor-host.yaml
#
# EIGENHRL_RUN_ID and EIGENHRL_HUB_ENDPOINT are the learner host's; EIGENHRL_HOST_ID names this host in the
# actors' ids (<host id>-actor-<replica>, unique across hosts; default: the host name). The world's settings
# (EIGENHRL_SIZE, EIGENHRL_MODE, EIGENHRL_OBS, ...) must be the learner host's too. More or fewer actors:
# change `replicas` below.
#
# Before the first start, copy the learner host's runs/<run-id>/secrets/ here, as it is (the `secrets` process
# checks it: the router's and the actors' credentials, the probe's, the router dictionary and the CA that
# signed the hub's certificate). The router authenticates to the hub with the router's credentials over TLS
# and enforces the run's access rules on this host's sessions (protocol/access.py); Zenoh retries the link
# while the hub is unreachable. The router is healthy once the learner answers through it, so the actors
# start when the learner host serves.
version: "0.5"
name: eigenhrl-actor-host

environment:
  - PYTHONUNBUFFERED=1

processes:
  secrets:
    description: checks that the learner host's credentials were copied here, complete and private
    command: python -m plumbing.credentials check
    log_location: runs/${EIGENHRL_RUN_ID}/logs/secrets.log
    availability:
      restart: "no"

  router:
    description: joins the hub at EIGENHRL_HUB_ENDPOINT (TLS) and serves this host's actors on loopback
    command: python -m plumbing.router --join "${EIGENHRL_HUB_ENDPOINT}"
    environment:
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/router.json
      - EIGENHRL_ZENOH_TLS_ROOT_CA=runs/${EIGENHRL_RUN_ID}/secrets/ca.pem
    depends_on:
      secrets:
        condition: process_completed_successfully
    log_location: runs/${EIGENHRL_RUN_ID}/logs/router.log
    readiness_probe:
      exec:
        # the learner, through this router and the hub: the link between the hosts is up
        command: python -m plumbing.probe learner --timeout 1 --wait 30 --credentials runs/${EIGENHRL_RUN_ID}/secrets/probe.json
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

  actor:
    description: rollout actors stepping batched four-room envs
    command: python -m actors --actor-id "$${EIGENHRL_HOST_ID:-$$(hostname)}-actor-$${PC_REPLICA_NUM}"
    replicas: 2
    environment:
      - EIGENHRL_ZENOH_CREDENTIALS=runs/${EIGENHRL_RUN_ID}/secrets/actor.json
    log_location: runs/${EIGENHRL_RUN_ID}/logs/actor.log
    depends_on:
      router:
        condition: process_healthy
    availability:
      restart: on_failure
      backoff_seconds: 2
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 10
