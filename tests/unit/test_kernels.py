"""The launcher's kernel preparation says what it compiles and how far along it is."""

from flightstack import kernels


def test_prepare_announces_each_kernel_group_in_turn(capsys):
    seconds = kernels.prepare()
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("preparing the compiled kernels")
    stages = [line for line in err if line.strip().startswith("kernels ")]
    assert [line.split()[1] for line in stages] == ["1/4:", "2/4:", "3/4:", "4/4:"]
    assert all(line.rstrip().endswith(" s") for line in stages)
    assert seconds > 0
