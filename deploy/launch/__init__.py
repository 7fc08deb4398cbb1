"""`scenaug launch`: the launcher, supervisor, child logs, progress and ETAs, end-of-run reports and monitoring, ACLs and zenoh configs."""
