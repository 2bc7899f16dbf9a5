"""The fast path: a fitted surrogate of the reference solver's Maxwell matrix (`surrogate`), its
geometric features (`features`), its ensemble of small networks (`ensemble`), the reference
solves at sampled limbs it is fitted and validated on (`solves`) and the fit itself (`fitting`)."""
