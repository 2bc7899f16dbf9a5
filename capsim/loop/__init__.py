"""A trial's closed loop: the tasks and their episodes (`task`, with the gown sleeve's watch in
`sleeve`), Algorithm 2's policy (`policy`), the follower that steps the arm along the limb
(`follow`), injected faults (`faults`), the sensor-fault monitor (`monitor`), one trial (`trial`),
the gymnasium environments (`envs`) and the rerun recording (`record`)."""
