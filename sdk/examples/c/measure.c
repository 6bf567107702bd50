/* The C API in one page: connect, show the tool, measure a wafer, wait for
 * it, and fetch one map into a buffer sized by asking first.
 *
 *   pmd_example_c TARGET WAFER_ID [MAP]
 *   pmd_example_c unix:/var/lib/pmdd/pmdd.sock sim-300-200 height
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "pmd/pmd.h"

static int fail(const char* what, int code) {
  fprintf(stderr, "%s: %s (%s)\n", what, pmd_last_error_message(), pmd_strerror(code));
  return 1;
}

int main(int argc, char** argv) {
  if (argc < 3) {
    fprintf(stderr, "usage: pmd_example_c TARGET WAFER_ID [MAP]\n");
    return 2;
  }
  const char* map_name = argc > 3 ? argv[3] : "height";
  printf("pmd SDK %s (header %s)\n", pmd_version(), PMD_SDK_VERSION);

  pmd_client* c = NULL;
  int rc = pmd_connect(argv[1], NULL, NULL, "operator", &c);
  if (rc != PMD_OK) {
    fail("connect", rc);
    return 3;
  }
  char version[64];
  if ((rc = pmd_daemon_version(c, version, sizeof version)) != PMD_OK) return fail("version", rc);
  printf("pmdd %s\n", version);

  pmd_tool_status st;
  if ((rc = pmd_get_status(c, &st)) != PMD_OK) return fail("status", rc);
  printf("state: %s\n", st.state_name);

  int64_t id = 0;
  if ((rc = pmd_start(c, argv[2], "", 0, PMD_KIND_PRE, NULL, &id)) != PMD_OK) return fail("start", rc);
  printf("measurement %lld started\n", (long long)id);

  pmd_measurement m;
  if ((rc = pmd_wait(c, id, 600000, &m)) != PMD_OK) return fail("wait", rc);
  printf("done: state %s, bow %.3f um, warp %.3f um\n", m.state_name, m.bow_um, m.warp_um);

  /* Ask the size first, then fetch into a buffer of that size. */
  size_t count = 0;
  pmd_map_grid grid;
  rc = pmd_fetch_map(c, id, map_name, NULL, 0, &count, &grid);
  if (rc != PMD_E_BUFFER_TOO_SMALL) return fail("map size", rc);
  float* values = (float*)malloc(count * sizeof(float));
  if (values == NULL) return 1;
  if ((rc = pmd_fetch_map(c, id, map_name, values, count, &count, &grid)) != PMD_OK) {
    free(values);
    return fail("fetch", rc);
  }
  size_t valid = 0;
  double sum = 0;
  for (size_t k = 0; k < count; ++k)
    if (!isnan(values[k])) {
      ++valid;
      sum += values[k];
    }
  printf("%s: %u x %u nodes at %.3f mm, %zu with data, mean %.6g %s\n", map_name, grid.nx, grid.ny, grid.dx_mm, valid,
         valid ? sum / (double)valid : 0.0, grid.unit);
  free(values);
  pmd_close(c);
  return 0;
}
