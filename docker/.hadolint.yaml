# apt packages come from the pinned Debian release of the base image; pinning each version would break
# the build on every security update.
ignored:
  - DL3008
failure-threshold: info
