"""What the model reads: the window cut from shard tracks (``cut``), each protocol's windows and samples
(``protocols``, ``pcpa``) and the tensors of a batch (``dataset``)."""
