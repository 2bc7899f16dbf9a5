"""A trial's closed loop: Algorithm 2's policy (`policy`), the follower that steps the arm along
the limb (`follow`), injected faults (`faults`), the sensor-fault monitor (`monitor`), one trial
(`trial`), the gymnasium environments (`envs`) and the rerun recording (`record`)."""
