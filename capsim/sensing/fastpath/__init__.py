"""The fast path: a fitted surrogate of the reference solver's Maxwell matrix (`surrogate`), its
geometric features (`features`), its ensemble of small networks (`ensemble`) and the limb poses
it is fitted and validated on (`poses`)."""
