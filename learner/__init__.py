"""The learner: TRPO/TRHPO trust-region updates and the weight broadcast (not built yet)."""
