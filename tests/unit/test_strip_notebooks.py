"""posegpt.utils.strip_notebooks: outputs, counts and run metadata go; the source stays."""

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

from posegpt.utils.strip_notebooks import main, needs_stripping, strip_file, stripped


def executed_notebook():
    code = new_code_cell("print(1)", execution_count=3)
    code.outputs = [new_output("stream", name="stdout", text="1\n")]
    code.metadata["execution"] = {"iopub.status.busy": "2024-01-01T00:00:00"}
    code.metadata["tags"] = ["keep-me"]
    nb = new_notebook(cells=[new_markdown_cell("# Title"), code])
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    nb.metadata["language_info"] = {
        "name": "python",
        "version": "3.11.7",
        "mimetype": "text/x-python",
    }
    nb.metadata["widgets"] = {"state": {}}
    return nb


def test_stripped_keeps_the_source_and_drops_what_a_run_adds():
    nb = executed_notebook()
    clean = stripped(nb)
    code = clean.cells[1]
    assert code.outputs == [] and code.execution_count is None
    assert code.source == "print(1)" and dict(code.metadata) == {"tags": ["keep-me"]}
    assert clean.cells[0] == nb.cells[0]
    assert dict(clean.metadata) == {
        "kernelspec": nb.metadata["kernelspec"],
        "language_info": {"name": "python"},
    }
    assert nb.cells[1].outputs  # the input is not changed
    assert stripped(clean) == clean
    nbformat.validate(clean)


def test_strip_file_and_the_check_mode(tmp_path, capsys):
    path = tmp_path / "a.ipynb"
    nbformat.write(executed_notebook(), path)
    assert needs_stripping(path)
    assert main(["--check", str(path)]) == 1
    assert "a.ipynb: holds outputs" in capsys.readouterr().err
    assert main([str(path)]) == 0
    assert not needs_stripping(path) and not strip_file(path)
    assert main(["--check", str(path)]) == 0


def test_an_unreadable_notebook_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.ipynb"
    bad.write_text("{not json")
    with pytest.raises(SystemExit) as info:
        main(["--check", str(bad)])
    assert info.value.code == 2
    assert f"error: {bad}: not a readable notebook" in capsys.readouterr().err
