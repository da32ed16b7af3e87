#include <cstdio>
int main() {
  std::fprintf(stderr, "plugflow-analyze: not implemented yet (issue 4)\n");
  return 2;
}
