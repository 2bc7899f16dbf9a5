"""The MuJoCo world: the PR2-style arm (`robot`), its inverse kinematics (`ik`) and compliant
control (`control`), the people and their scripted motions (`human`), the scene that composes
them (`scene`), the path along a limb (`traversal`), and the bathing washcloth and powder."""
