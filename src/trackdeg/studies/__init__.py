"""The paper's parametric studies and the design chart: case runner, studies, figures."""
