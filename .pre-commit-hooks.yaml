# pre-commit hook for repositories that keep ccmc robot and task files.
# Use it from a lab's .pre-commit-config.yaml:
#   - repo: <this repository>
#     rev: <tag>
#     hooks:
#       - id: ccmc-validate
#         files: ^(robots|tasks)/.*\.ya?ml$
- id: ccmc-validate
  name: ccmc validate (robot and task files)
  description: Check ccmc robot and task YAML files; one file:line:col line per error.
  entry: ccmc validate --quiet
  language: python
  files: ^(robots|tasks)/.*\.ya?ml$
  types: [yaml]
