"""bench/bench_online.py's FLOP count: FlopCounterMode counts nothing inside nn.LSTM, so the bench counts the
LSTMs from their shapes; the count must equal what the counter sees for the same LSTM unrolled as cells."""
import torch
from scriptkit import load_script
from torch.utils.flop_counter import FlopCounterMode


def _bench():
    return load_script("bench/bench_online.py")


def test_recurrent_flops_equal_the_counted_flops_of_the_lstm_unrolled_as_cells():
    lstm, x = torch.nn.LSTM(15, 32, num_layers=2, batch_first=True), torch.randn(5, 7, 15)
    cells = [torch.nn.LSTMCell(15, 32), torch.nn.LSTMCell(32, 32)]
    with torch.no_grad(), FlopCounterMode(display=False) as unrolled:
        seq = x
        for cell in cells:
            h, c, outs = torch.zeros(5, 32), torch.zeros(5, 32), []
            for t in range(x.shape[1]):
                h, c = cell(seq[:, t], (h, c))
                outs.append(h)
            seq = torch.stack(outs, dim=1)
    assert unrolled.get_total_flops() > 0
    assert _bench().recurrent_flops(lstm, x) == unrolled.get_total_flops()


def test_flops_per_window_adds_the_lstms_to_what_the_counter_sees():
    bench = _bench()

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.lstm, self.head = torch.nn.LSTM(4, 8, batch_first=True), torch.nn.Linear(8, 2)

        def forward(self, x):
            return self.head(self.lstm(x)[0][:, -1])

    net, x = Net(), torch.randn(3, 6, 4)
    total, counted = bench.model_flops(net, x)
    assert counted == 2 * 3 * 8 * 2  # the head alone
    assert total == counted + bench.recurrent_flops(net.lstm, x)
