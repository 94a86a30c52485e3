# Example GitHub Actions workflow gating a repository on `biorob-ocp check` (copy to .github/workflows/).
name: trajectory-limits
on: [push, pull_request]
jobs:
  check:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with: {python-version: "3.11"}
      - run: bash examples/03_ci_check.sh
      - if: always()
        uses: actions/upload-artifact@v4
        with: {name: verification, path: out/ci}
