"""Detection: every threshold setting kind (the lecture's ``th`` and ``σ`` bands, CUSUM, χ²,
activity-adaptive, signature-matched, the actuator-fault CUSUM), their schedules and fields,
the decision and isolation chain and fault signatures (``docs/architecture.md``)."""
