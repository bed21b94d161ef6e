"""Deployment: the policy server (`manidp.deploy.server`, `manidp serve`) and its wire format
(`manidp.deploy.protocol`); the robot-side client is `manidp.client`. Nothing is imported here, so
that the client loads without torch."""
