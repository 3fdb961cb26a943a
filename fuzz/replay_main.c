/* Runs a fuzz target's entry point over files and folders named on the command line, without
 * libFuzzer: the seed corpus and the regression inputs of past findings (fuzz/regress/) go
 * through every target in the ordinary test suite, and under ASan+UBSan in CI. */
#include <dirent.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t n);

static int run_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "replay: cannot open %s\n", path);
        return 1;
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    rewind(f);
    uint8_t *buf = malloc(n > 0 ? (size_t)n : 1);
    if (!buf || (n > 0 && fread(buf, 1, (size_t)n, f) != (size_t)n)) {
        fprintf(stderr, "replay: cannot read %s\n", path);
        fclose(f);
        free(buf);
        return 1;
    }
    fclose(f);
    LLVMFuzzerTestOneInput(buf, (size_t)n);
    free(buf);
    return 0;
}

static int cmp(const void *a, const void *b) {
    return strcmp(*(char *const *)a, *(char *const *)b);
}

int main(int argc, char **argv) {
    int files = 0, bad = 0;
    for (int i = 1; i < argc; i++) {
        struct stat st;
        if (stat(argv[i], &st) != 0) continue; /* optional folders (fuzz/regress/<t>) */
        if (!S_ISDIR(st.st_mode)) {
            bad |= run_file(argv[i]);
            files++;
            continue;
        }
        DIR *d = opendir(argv[i]);
        if (!d) continue;
        char *names[4096];
        int k = 0;
        struct dirent *e;
        while ((e = readdir(d)) && k < 4096)
            if (e->d_name[0] != '.') names[k++] = strdup(e->d_name);
        closedir(d);
        qsort(names, (size_t)k, sizeof *names, cmp);
        for (int j = 0; j < k; j++) {
            char p[8192];
            snprintf(p, sizeof p, "%s/%s", argv[i], names[j]);
            bad |= run_file(p);
            files++;
            free(names[j]);
        }
    }
    printf("replayed %d inputs\n", files);
    if (files == 0) {
        fprintf(stderr, "replay: no inputs\n");
        return 1;
    }
    return bad;
}
